"""The footer every screen uses: Textual's footer, rebuilt only when the keys it shows change."""

from __future__ import annotations

from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.widgets import Footer, Input
from textual.widgets._footer import FooterKey

from tui.widgets.footer import SteadyFooter


class Form(App):
    BINDINGS = [Binding("ctrl+n", "next", "Next"), Binding("ctrl+b", "back", "Back")]

    def __init__(self, footer: type[Footer]) -> None:
        super().__init__()
        self.footer = footer
        self.can_go_back = True

    def compose(self) -> ComposeResult:
        for k in range(6):
            yield Input(id=f"answer{k}")
        yield self.footer()

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        return None if action == "back" and not self.can_go_back else True  # None: shown disabled


def keys(app: App) -> list[tuple[str, bool]]:
    shown = [key for key in app.query(FooterKey) if key.action != "command_palette"]
    return [(key.description, key.has_class("-disabled")) for key in shown]


async def test_focus_moving_through_a_form_rebuilds_textuals_footer_but_not_this_one():
    for footer, rebuilt in ((Footer, True), (SteadyFooter, False)):
        app = Form(footer)
        async with app.run_test() as pilot:
            await pilot.pause()
            first = list(app.query(FooterKey))
            assert keys(app) == [("Next", False), ("Back", False)]
            for _ in range(5):
                await pilot.press("tab")
                await pilot.pause()
            assert keys(app) == [("Next", False), ("Back", False)]
            assert (list(app.query(FooterKey)) != first) is rebuilt, footer.__name__


async def test_a_key_that_changes_is_shown_changed():
    app = Form(SteadyFooter)
    async with app.run_test() as pilot:
        await pilot.pause()
        app.can_go_back = False
        app.screen.refresh_bindings()
        await pilot.pause()
        assert keys(app) == [("Next", False), ("Back", True)]
        app.bind("ctrl+s", "save", description="Save")
        app.screen.refresh_bindings()
        await pilot.pause()
        assert [d for d, _ in keys(app)] == ["Next", "Back", "Save"]
