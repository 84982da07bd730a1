"""The window's actions, menus and tool bar, declared as data.

:func:`build_actions` makes every ``QAction`` (stored on the window as ``act_<name>`` and in
``window.actions``); :data:`MENUS` and :data:`TOOLBAR` list them by name, so a new command is one
entry in ``build_actions`` and its name in a menu list (a module that adds its own command calls
``add_action`` and ``menu("&File")``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from edgedeform.app.paths import SAMPLES
from edgedeform.app.render import UP_AXES
from edgedeform.core.intake import MESH_EXTENSIONS
from PySide6.QtGui import QAction, QActionGroup, QKeySequence
from PySide6.QtWidgets import QDoubleSpinBox, QLabel, QMenu

HANDLE_RADIUS_STEP = 1.25  # [ and ] divide or multiply the handle radius by this
VIEW_KEYS = (("front", "1"), ("side", "3"), ("top", "7"), ("iso", "0"))

# Menus, in the menu bar's order: action names ("-" a separator, "menu:<name>" a sub-menu the
# window fills itself, "views" / "up" the view actions).
MENUS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("&File", ("open", "menu:recent", "menu:samples", "-", "save_mesh", "save_displacement",
               "save_session", "load_session", "load_landmarks", "screenshot", "-", "quit")),
    ("&Edit", ("undo", "redo", "release", "reset_all", "fix_region", "load_selection",
               "smaller_handle", "larger_handle", "cancel")),
    ("&Graph", ("build", "cancel")),
    ("&View", ("lines", "see_through", "distortion", "ghost", "help_overlay", "reset_camera",
               "views", "menu:up")),
    ("&Help", ("help", "about")),
)  # fmt: skip
TOOLBAR = ("open", "save_mesh", "save_session", "-", "undo", "redo", "reset_all", "-", "build",
           "lines", "distortion", "ghost", "reset_camera", "views", "-")  # fmt: skip
SUBMENU_TITLES = {"recent": "Open &recent", "samples": "&Samples", "up": "&Up axis"}


def sample_meshes() -> list[Path]:
    """Mesh files in the repository's ``sample_meshes`` folder."""
    if not SAMPLES.is_dir():
        return []
    return sorted(p for p in SAMPLES.iterdir() if p.suffix.lower() in MESH_EXTENSIONS)


def add_action(window, name: str, text: str, slot: Callable[..., Any], shortcut=None,
               tip: str = "", checkable: bool = False) -> QAction:  # fmt: skip
    """A new action of the window, kept as ``window.act_<name>`` and ``window.actions[name]``."""
    action = QAction(text, window)
    if shortcut is not None:
        shortcuts = shortcut if isinstance(shortcut, list) else [shortcut]
        action.setShortcuts([QKeySequence(s) for s in shortcuts])
    if tip:
        action.setStatusTip(tip)
        action.setToolTip(tip)
    action.setCheckable(checkable)
    if checkable:
        action.toggled.connect(slot)
    else:
        action.triggered.connect(lambda _checked=False: slot())
    window.actions[name] = action
    setattr(window, f"act_{name}", action)
    return action


def build_actions(w) -> None:
    """Every action of the main window ``w`` (its slots are the window's methods)."""
    w.actions = {}

    def a(name, *args, **kwargs):
        return add_action(w, name, *args, **kwargs)

    a("open", "&Open mesh…", w.open_dialog, QKeySequence.StandardKey.Open,
      "Open an STL, PLY, OBJ, VTK, VTP or OFF file")  # fmt: skip
    a("save_mesh", "&Save deformed mesh as…", w.save_mesh_dialog, "Ctrl+S",
      "Write the deformed mesh (never onto the input)")  # fmt: skip
    a("save_displacement", "Save &displacement with the mesh", lambda _on: None, None,
      "Add point data 'displacement' and 'displacement_magnitude' (VTP or VTK) when saving the "
      "deformed mesh, for ParaView", checkable=True)  # fmt: skip
    a("save_session", "Save s&ession as…", w.save_session_dialog, "Ctrl+Shift+S",
      "Write mesh, settings and constraints as a session")  # fmt: skip
    a("load_session", "&Load session…", w.load_session_dialog, "Ctrl+Shift+O",
      "Open a session made here or by hand")  # fmt: skip
    a("load_landmarks", "Load lan&dmarks…", w.load_landmarks_dialog, None,
      "Landmarks where they are and where they go (Slicer .mrk.json, .fcsv, CSV), paired by "
      "label")  # fmt: skip
    a("screenshot", "Export screens&hot…", w.screenshot_dialog, "Ctrl+E",
      "Save the 3-D view as a PNG")  # fmt: skip
    a("quit", "&Quit", w.close, QKeySequence.StandardKey.Quit)
    a("undo", "&Undo", w.undo, ["Ctrl+Z"])
    a("redo", "&Redo", w.redo, ["Ctrl+Shift+Z", "Ctrl+Y"])
    a("release", "Re&lease last node", w.release_last, "Delete",
      "Free the node clicked or dragged last")  # fmt: skip
    a("reset_all", "Reset &all constraints", w.reset_all, "Ctrl+Shift+R",
      "Free every node (undoable)")  # fmt: skip
    a("fix_region", "Fix &region…", w.fix_region_dialog, "Ctrl+R",
      "Fix every vertex within a radius of the last picked surface point (soft handles)")
    a("load_selection", "Load selection (.&sel)…", w.load_selection_dialog, None,
      "Fix the 0 vertices and add the 2 vertices as handles at rest")  # fmt: skip
    a("build", "&Build graph", w.build_graph, "Ctrl+B",
      "Build key points and graph with the panel's settings")  # fmt: skip
    a("cancel", "&Cancel", w.cancel, "Esc", "Cancel the build or the drag")
    a("lines", "Graph &lines", w.set_lines_visible, "G", checkable=True)
    w.act_lines.setChecked(True)
    a("see_through", "&See-through surface", w.set_see_through, "T", checkable=True)
    a("distortion", "Colour by &distortion", w.set_distortion_visible, "D",
      "Colour the surface by the local ARAP energy a_i (0 = rigid)", checkable=True)
    a("ghost", "&Rest ghost", w.set_ghost_visible, "R",
      "Show the undeformed shape as a translucent ghost", checkable=True)
    a("help_overlay", "&Help overlay", w.set_help_visible, "F1", checkable=True)
    w.act_help_overlay.setChecked(True)
    a("reset_camera", "Reset &camera", w.reset_camera, "Home")
    w.act_views = {
        name: a(f"view_{name}", f"&{name.capitalize()} view", lambda n=name: w.set_view(n), key,
                f"Look at the mesh from the {name} ({key})")
        for name, key in VIEW_KEYS
    }  # fmt: skip
    w.up_group = QActionGroup(w)
    w.act_up = {}
    for choice in ("auto", *UP_AXES):
        text = "&Auto (detected)" if choice == "auto" else f"{choice.upper()} up"
        action = a(f"up_{choice}", text, lambda checked, c=choice: checked and w.set_up_axis(c),
                   tip="Which axis of the mesh points up in the views", checkable=True)
        w.up_group.addAction(action)
        w.act_up[choice] = action
    w.act_up["auto"].blockSignals(True)  # the start state: nothing to turn nor to say
    w.act_up["auto"].setChecked(True)
    w.act_up["auto"].blockSignals(False)
    a("smaller_handle", "S&maller handle",
      lambda: w.scale_handle_radius(1.0 / HANDLE_RADIUS_STEP), "[",
      "Shrink the surface-handle radius")  # fmt: skip
    a("larger_handle", "L&arger handle", lambda: w.scale_handle_radius(HANDLE_RADIUS_STEP), "]",
      "Grow the surface-handle radius")  # fmt: skip
    a("help", "&Interaction…", w.show_help)
    a("about", "&About", w.show_about)


def _fill(w, target, names) -> None:
    for name in names:
        if name == "-":
            target.addSeparator()
        elif name == "views":
            for action in w.act_views.values():
                target.addAction(action)
        elif name.startswith("menu:"):
            key = name[len("menu:"):]
            sub = target.addMenu(SUBMENU_TITLES[key])
            setattr(w, f"{key}_menu", sub)
        else:
            target.addAction(w.actions[name])


def build_menus(w) -> None:
    """The menu bar from :data:`MENUS`; ``w.menus[title]`` holds each menu."""
    bar = w.menuBar()
    w.menus = {}
    for title, names in MENUS:
        w.menus[title] = menu = bar.addMenu(title)
        _fill(w, menu, names)
    w.recent_menu.aboutToShow.connect(w._fill_recent_menu)
    for path in sample_meshes():
        action = w.samples_menu.addAction(path.name)
        action.triggered.connect(lambda _checked=False, p=path: w.open_mesh(p))
    w.samples_menu.setEnabled(bool(sample_meshes()))
    for action in w.act_up.values():
        w.up_menu.addAction(action)
    w.up_menu.aboutToShow.connect(w._label_detected_up)


def menu(w, title: str) -> QMenu:
    """The window's menu of that title ("&File", "&Edit", …)."""
    return w.menus[title]


def build_toolbar(w) -> None:
    """The tool bar from :data:`TOOLBAR`, then the handle-radius box."""
    tools = w.addToolBar("Main")
    tools.setObjectName("main-toolbar")
    _fill(w, tools, TOOLBAR)
    tools.addWidget(QLabel(" Handle radius "))
    w.handle_radius = QDoubleSpinBox()
    w.handle_radius.setDecimals(4)
    w.handle_radius.setRange(0.0, 1e9)
    w.handle_radius.setToolTip(
        "Radius of a surface handle in world units ([ and ] change it); the circle around the "
        "pointer shows it"
    )
    w.handle_radius.valueChanged.connect(w._handle_radius_changed)
    tools.addWidget(w.handle_radius)
