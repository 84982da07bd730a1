"""The gesture table is one source: README, help overlay and Help dialog are made from it."""

from __future__ import annotations

from edgedeform.app.gui.gestures import GESTURES, help_html, markdown_table, overlay_text
from edgedeform.app.paths import REPO


def test_readme_holds_the_gesture_table():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    assert markdown_table() in readme
    # and no other gesture row: the README's table is exactly the code's
    start = readme.index("| gesture | effect |")
    table = readme[start : readme.index("\n\n", start)]
    assert table == markdown_table()


def test_overlay_and_dialog_list_every_gesture():
    from edgedeform.app.gui.scene import HELP_TEXT

    assert HELP_TEXT == overlay_text()
    lines = overlay_text().splitlines()
    assert len(lines) == len(GESTURES)
    html = help_html()
    for (gesture, effect), line in zip(GESTURES, lines, strict=True):
        assert line.startswith(gesture + ":")
        assert f"<b>{gesture}</b>" in html and effect in html
