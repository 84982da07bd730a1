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


def test_the_dialog_lists_every_gesture_and_the_overlay_the_first_ones():
    from edgedeform.app.gui.gestures import OVERLAY_GESTURES, OVERLAY_MORE
    from edgedeform.app.gui.scene import HELP_TEXT

    assert HELP_TEXT == overlay_text()
    lines = overlay_text().splitlines()
    effects = dict(GESTURES)
    # the overlay: the chosen rows of the table, in the table's order, then where the rest is
    assert len(lines) == len(OVERLAY_GESTURES) + 1 < len(GESTURES)
    order = [g for g, _ in GESTURES]
    at = [order.index(g) for g in OVERLAY_GESTURES]
    assert at == sorted(at)
    for gesture, line in zip(OVERLAY_GESTURES, lines, strict=False):
        assert line == f"{gesture}: {effects[gesture].split(';')[0]}"
    assert lines[-1] == OVERLAY_MORE and "Interaction" in OVERLAY_MORE and "F1" in OVERLAY_MORE
    html = help_html()
    for gesture, effect in GESTURES:
        assert f"<b>{gesture}</b>" in html and effect in html
