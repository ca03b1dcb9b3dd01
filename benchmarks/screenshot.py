"""Write docs/screenshot.svg: the demo's main screen at 160x50 (default layout, seed 0).

    .venv/bin/python benchmarks/screenshot.py [--out docs/screenshot.svg]

The robot-initiated controller runs until its first alarm, one card is
turned, and the screen is saved with Textual's own SVG export.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


async def shoot(out: Path) -> None:
    sys.path.insert(0, str(ROOT))
    from core.sim.layout import load_layout
    from core.sim.policyfile import cached_policy
    from core.resources import default_layout_path
    from tui.demo_app import DemoApp

    layout = load_layout(default_layout_path())
    policy = cached_policy(layout, 0, cache=Path(tempfile.mkdtemp(prefix="handover-shot-")))
    app = DemoApp(layout, policy=policy, controller="robot", autoplay=False)
    async with app.run_test(size=(160, 50)) as pilot:
        while app.view is None or not app.view.is_mounted:
            await pilot.pause(0.02)
        await pilot.press("d", "enter")
        for _ in range(400):
            if app.engine.alarm_active:
                break
            app.step()
        await pilot.pause(0.1)
        out.parent.mkdir(parents=True, exist_ok=True)
        app.save_screenshot(out.name, path=str(out.parent))
    print(f"wrote {out} (alarm shown: {app.engine.alarm_active}, robot actions: {app.engine.stats.robot_actions})")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "screenshot.svg")
    asyncio.run(shoot(ap.parse_args().out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
