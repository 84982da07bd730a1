"""The side panel: graph settings with Build and Cancel, display toggles, constraint summary."""

from __future__ import annotations

from typing import Any

from edgedeform.core.options import GraphOptions, Setting, SolverOptions, settings_of
from PySide6.QtCore import Qt
from PySide6.QtGui import QColor, QPainter, QPixmap
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QFormLayout,
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QProgressBar,
    QPushButton,
    QSpinBox,
    QToolButton,
    QVBoxLayout,
    QWidget,
)


class SettingField:
    """The widget of one ``core.options.Setting``: a spin box, a choice or an exact number.

    Floats are edited as text holding Python's shortest round-trip repr, so what a session
    stores is what the field shows, bit for bit; the value is checked by the setting itself.
    """

    def __init__(self, setting: Setting) -> None:
        self.setting = setting
        if setting.choices:
            self.widget: QWidget = QComboBox()
            self.widget.addItems(list(setting.choices))
        elif setting.kind is int:
            self.widget = QSpinBox()
            self.widget.setRange(int(setting.low), int(setting.high))
        else:
            self.widget = QLineEdit()
        self.widget.setToolTip(f"{setting.meaning} ({setting.describe_range()})")
        self.set(setting.default)

    def set(self, value: Any) -> None:
        if isinstance(self.widget, QComboBox):
            self.widget.setCurrentText(value)
        elif isinstance(self.widget, QSpinBox):
            self.widget.setValue(int(value))
        else:
            self.widget.setText(repr(float(value)))

    def value(self) -> Any:
        """The shown value, checked (SettingError names the setting when it is bad)."""
        if isinstance(self.widget, QComboBox):
            return self.setting.check(self.widget.currentText())
        if isinstance(self.widget, QSpinBox):
            return self.setting.check(self.widget.value())
        text = self.widget.text().strip()
        try:
            number: Any = float(text)
        except ValueError:
            number = text
        return self.setting.check(number)


LABELS = {
    "nodes": "Nodes",
    "k": "K",
    "weights": "Weights",
    "sampling": "Sampling",
    "blending": "Blending",
    "length_weight": "Length weight α",
    "collapse_order": "Collapse order",
    "w_reg": "w_reg",
    "w_rot": "w_rot",
    "scale_rigidity": "Scale rigidity λ",
    "w_con": "w_con",
    "energy": "Energy",
    "epsilon": "ε",
    "max_iterations": "Iterations",
}


def _dot(rgb, diameter: int, opacity: float = 1.0) -> QPixmap:
    """A filled circle with a dark outline (so white shows on the panel), as an icon."""
    size = diameter + 2
    pixmap = QPixmap(size, size)
    pixmap.fill(Qt.GlobalColor.transparent)
    painter = QPainter(pixmap)
    painter.setRenderHint(QPainter.RenderHint.Antialiasing)
    colour = QColor(*(int(c) for c in rgb))
    colour.setAlphaF(opacity)
    painter.setBrush(colour)
    painter.setPen(QColor(60, 60, 60))
    painter.drawEllipse(1, 1, diameter - 1, diameter - 1)
    painter.end()
    return pixmap


class Legend(QGroupBox):
    """What the colours in the view mean (``app.gui.scene``'s colours): nodes, surface handles,
    and the rest shape's ghost while it shows. Out of the view, so it never hides the model,
    and always the same size."""

    def __init__(self, parent: QWidget | None = None) -> None:
        from edgedeform.app.gui.scene import GHOST_COLOR, GHOST_OPACITY, STATE_COLORS

        super().__init__("Legend", parent)
        grid = QGridLayout(self)
        grid.setContentsMargins(8, 4, 8, 4)
        # Two columns, nodes and surface handles: the panel must fit the default window.
        cells = [
            (_dot(STATE_COLORS[0], 12), "free node"),
            (_dot(STATE_COLORS[1], 12), "fixed node"),
            (_dot(STATE_COLORS[2], 12), "moved node"),
            (_dot(STATE_COLORS[1], 7), "fixed handle"),
            (_dot(STATE_COLORS[2], 7), "moved handle"),
            (_dot([255 * c for c in GHOST_COLOR], 12, max(GHOST_OPACITY, 0.5)), "rest shape"),
        ]
        self.labels: list[QLabel] = []
        marks: list[QLabel] = []
        for index, (icon, text) in enumerate(cells):
            row, column = index % 3, 2 * (index // 3)
            mark = QLabel()
            mark.setPixmap(icon)
            label = QLabel(text)
            grid.addWidget(mark, row, column)
            grid.addWidget(label, row, column + 1)
            self.labels.append(label)
            marks.append(mark)
        self.setToolTip("Fixed: held where it is (blue); a handle is a patch of surface "
                        "vertices (the small dots); the rest shape shows with R")  # fmt: skip
        self._ghost_row = (marks[-1], self.labels[-1])
        self.set_ghost(False)

    def set_ghost(self, on: bool) -> None:
        """Show the ghost's row (the space stays: the panel does not jump)."""
        for widget in self._ghost_row:
            policy = widget.sizePolicy()
            policy.setRetainSizeWhenHidden(True)
            widget.setSizePolicy(policy)
            widget.setVisible(bool(on))


class SidePanel(QWidget):
    """Widgets only; the window connects them to its actions."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        layout = QVBoxLayout(self)

        self.open_button = QPushButton("Open mesh…")
        self.open_button.setToolTip("Open an STL, PLY, OBJ, VTK, VTP or OFF file (Ctrl+O)")
        layout.addWidget(self.open_button)

        graph = QGroupBox("Deformation graph")
        form = QFormLayout(graph)
        # One field per setting of core.options, in its order: nothing listed twice.
        every = settings_of("graph") + settings_of("solver")
        self.fields = {s.name: SettingField(s) for s in every}
        for setting in settings_of("graph"):
            form.addRow(LABELS.get(setting.name, setting.name), self.fields[setting.name].widget)
        # The solver's settings fold away (the defaults serve most meshes) behind a button that
        # says what it does: a checkbox would read as "solver on/off".
        self.solver_toggle = QToolButton()
        self.solver_toggle.setText("Solver settings")
        self.solver_toggle.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextBesideIcon)
        self.solver_toggle.setArrowType(Qt.ArrowType.RightArrow)
        self.solver_toggle.setCheckable(True)
        self.solver_toggle.setAutoRaise(True)
        self.solver_toggle.setToolTip("Show or hide the solver's settings")
        solver_rows = QWidget()
        solver_rows_form = QFormLayout(solver_rows)
        solver_rows_form.setContentsMargins(12, 0, 0, 0)
        for setting in settings_of("solver"):
            solver_rows_form.addRow(LABELS.get(setting.name, setting.name),
                                    self.fields[setting.name].widget)  # fmt: skip
        solver_rows.setVisible(False)

        def fold(open_: bool) -> None:
            solver_rows.setVisible(open_)
            arrow = Qt.ArrowType.DownArrow if open_ else Qt.ArrowType.RightArrow
            self.solver_toggle.setArrowType(arrow)

        self.solver_toggle.toggled.connect(fold)
        form.addRow(self.solver_toggle)
        form.addRow(solver_rows)
        self.nodes = self.fields["nodes"].widget
        self.k = self.fields["k"].widget
        self.weights = self.fields["weights"].widget
        self.build_button = QPushButton("Build graph")
        form.addRow(self.build_button)
        self.progress = QProgressBar()
        self.progress.setRange(0, 100)
        self.cancel_button = QPushButton("Cancel")
        row = QHBoxLayout()
        row.addWidget(self.progress, 1)
        row.addWidget(self.cancel_button)
        form.addRow(row)
        self.graph_info = QLabel("no graph")
        self.graph_info.setWordWrap(True)
        form.addRow(self.graph_info)
        layout.addWidget(graph)

        display = QGroupBox("Display")
        column = QVBoxLayout(display)
        self.show_lines = QCheckBox("Graph lines")
        self.show_lines.setChecked(True)
        self.see_through = QCheckBox("See-through surface")
        self.show_help = QCheckBox("Help overlay")
        self.show_help.setChecked(True)
        for box in (self.show_lines, self.see_through, self.show_help):
            column.addWidget(box)
        layout.addWidget(display)

        self.legend = Legend()
        layout.addWidget(self.legend)

        edits = QGroupBox("Constraints")
        column = QVBoxLayout(edits)
        self.constraint_info = QLabel("Nodes: 0 fixed, 0 moved")
        self.constraint_info.setWordWrap(True)
        column.addWidget(self.constraint_info)
        row = QHBoxLayout()
        self.undo_button = QPushButton("Undo")
        self.redo_button = QPushButton("Redo")
        row.addWidget(self.undo_button)
        row.addWidget(self.redo_button)
        column.addLayout(row)
        self.reset_button = QPushButton("Reset all")
        column.addWidget(self.reset_button)
        layout.addWidget(edits)

        layout.addStretch(1)  # the gestures are in the help overlay and Help ▸ Interaction
        self.set_building(False)

    def options(self) -> tuple[GraphOptions, SolverOptions]:
        """The options the widgets show (SettingError for a bad value, naming it)."""
        values = {name: f.value() for name, f in self.fields.items()}
        graph = GraphOptions(**{s.name: values[s.name] for s in settings_of("graph")})
        solver = SolverOptions(**{s.name: values[s.name] for s in settings_of("solver")})
        return graph, solver

    def show_options(self, graph: GraphOptions, solver: SolverOptions) -> None:
        """Show the options of a loaded session or built graph."""
        for name, value in {**graph.to_dict(), **solver.to_dict()}.items():
            self.fields[name].set(value)

    def set_building(self, building: bool) -> None:
        """Switch between the Build button and the progress bar with Cancel."""
        self.build_button.setEnabled(not building)
        self.progress.setVisible(building)
        self.cancel_button.setVisible(building)
        self.cancel_button.setEnabled(building)
        if building:
            self.progress.setValue(0)
