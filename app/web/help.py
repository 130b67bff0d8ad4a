"""The help tab ("?"): how to annotate and tune, from ``static/help.md`` (prose kept out of the code)."""

from __future__ import annotations

from pathlib import Path

from app.web.context import PANELS, ClientView, Panel, PanelSpec

HELP_FILE = Path(__file__).resolve().parents[2] / "static" / "help.md"


def help_markdown() -> str:
    """The help page; a missing or unreadable file is said on the page rather than breaking the tab."""
    try:
        return HELP_FILE.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        return f"*Help is missing: cannot read {HELP_FILE} ({err}).*"


class HelpPanel(Panel):
    def __init__(self, view: ClientView) -> None:
        super().__init__(view)
        self.page = view.client.gui.add_markdown(help_markdown())


if all(p.name != "help" for p in PANELS):
    PANELS.append(PanelSpec("help", "?", 90, HelpPanel))  # "?": a sixth word-sized tab wraps the tab row
