"""Terminal front end of confidence-handover: the `handover` command and the Textual app.

Importing this package is cheap: Textual, Rich, scipy and matplotlib are
imported inside the commands that use them, so `handover --help` is fast.
"""
