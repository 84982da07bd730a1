import numpy as np
from gui_support import *
from PySide6.QtCore import QPoint, Qt
from PySide6.QtTest import QTest
import test_gui_window as T
from test_gui_window import opened, window, dialogs, state_dir, mesh_copy  # noqa

def test_dbg(opened, qtbot, tmp_path):
    w = opened
    a, b = T.two_far_nodes(w)
    n0 = np.array(w.scene.surface.point_data["Normals"])
    img0 = w.export_screenshot(tmp_path / "0.png")
    start = widget_point(w, node_display(w, b))
    drag(qtbot, w, start, start + QPoint(70, -45), steps=5, pause_ms=15)
    n1 = np.array(w.scene.surface.point_data["Normals"])
    w.act_undo.trigger()
    n2 = np.array(w.scene.surface.point_data["Normals"])
    print("n1-n0", np.abs(n1 - n0).max(), "n2-n0", np.abs(n2 - n0).max())
    mapper_in = w.scene.surface_actor.mapper.GetInput()
    print(mapper_in is w.scene.surface, mapper_in.GetPointData().GetNormals().GetName())
    nm = np.array(mapper_in.point_data["Normals"])
    print("mapper normals - n0", np.abs(nm - n0).max())
    img2 = w.export_screenshot(tmp_path / "2.png")
    from app.render import compare_images
    print("cmp", compare_images(img0, img2))
    w.scene.surface.Modified(); w.editor.render()
    img3 = w.export_screenshot(tmp_path / "3.png")
    print("cmp after Modified", compare_images(img0, img3))
