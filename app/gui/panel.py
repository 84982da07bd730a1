"""The side panel: graph settings with Build and Cancel, display toggles, constraint summary."""

from __future__ import annotations

from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QFormLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QProgressBar,
    QPushButton,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from app.gui.model import GraphSettings
from core.skin import WEIGHT_MODES

MAX_NODES = 100_000
MAX_K = 32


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
        self.nodes = QSpinBox()
        self.nodes.setRange(4, MAX_NODES)
        self.nodes.setValue(GraphSettings.nodes)
        self.nodes.setToolTip("Number of key points (graph nodes)")
        self.k = QSpinBox()
        self.k.setRange(1, MAX_K)
        self.k.setValue(GraphSettings.k)
        self.k.setToolTip("Nearest nodes blended per vertex")
        self.weights = QComboBox()
        self.weights.addItems(list(WEIGHT_MODES))
        self.weights.setCurrentText(GraphSettings.weights)
        self.weights.setToolTip("sumner: (1 - d/dmax)^2 weights; uniform: 1/K")
        form.addRow("Nodes", self.nodes)
        form.addRow("K", self.k)
        form.addRow("Weights", self.weights)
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

        edits = QGroupBox("Constraints")
        column = QVBoxLayout(edits)
        self.constraint_info = QLabel("0 fixed, 0 moved")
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

    def settings(self) -> GraphSettings:
        """The graph settings the widgets show."""
        return GraphSettings(self.nodes.value(), self.k.value(), self.weights.currentText())

    def show_settings(self, settings: GraphSettings) -> None:
        """Show ``settings`` (after a session was loaded)."""
        self.nodes.setValue(settings.nodes)
        self.k.setValue(settings.k)
        self.weights.setCurrentText(settings.weights)

    def set_building(self, building: bool) -> None:
        """Switch between the Build button and the progress bar with Cancel."""
        self.build_button.setEnabled(not building)
        self.progress.setVisible(building)
        self.cancel_button.setVisible(building)
        self.cancel_button.setEnabled(building)
        if building:
            self.progress.setValue(0)
