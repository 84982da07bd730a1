"""Landmark files (Slicer markups, .fcsv, CSV/TSV, point sets) read strictly, frames converted,
paired by label, written back; the mesh's SPACE= tag."""

from __future__ import annotations

import json

import numpy as np
import pytest
import pyvista as pv
from edgedeform.core.errors import LandmarkError
from edgedeform.core.landmarks import (
    landmarks_csv,
    markups_json,
    mesh_space,
    pair_landmarks,
    read_landmarks,
)

POINTS = np.array([[1.5, -2.25, 3.0], [-4.0, 5.125, -6.5], [7.0, 8.0, 9.75]])
LABELS = ["A-1", "B, with comma", "C"]
PAIRS = list(zip(LABELS, POINTS, strict=True))


def _markups(system="LPS", **extra):
    markup = {"type": "Fiducial", "coordinateSystem": system, "controlPoints": [
        {"label": label, "position": list(map(float, p))} for label, p in PAIRS
    ], **extra}  # fmt: skip
    return {"@schema": "x", "markups": [markup]}


def test_markups_json_in_both_frames(tmp_path):
    for system, sign in (("LPS", 1), ("RAS", -1)):
        path = tmp_path / f"p_{system}.mrk.json"
        flipped = POINTS * [sign, sign, 1]
        document = _markups(system)
        for point, p in zip(document["markups"][0]["controlPoints"], flipped, strict=True):
            point["position"] = list(map(float, p))
        path.write_text(json.dumps(document))
        found = read_landmarks(path)
        assert found.labels == tuple(LABELS) and found.system == system
        np.testing.assert_array_equal(found.in_frame("LPS"), POINTS)  # exact: x, y negated


def test_markups_default_frame_is_lps_and_units_are_checked(tmp_path):
    document = _markups()
    del document["markups"][0]["coordinateSystem"]
    (tmp_path / "a.mrk.json").write_text(json.dumps(document))
    assert read_landmarks(tmp_path / "a.mrk.json").system == "LPS"
    (tmp_path / "b.mrk.json").write_text(json.dumps(_markups(coordinateUnits="um")))
    with pytest.raises(LandmarkError, match="coordinateUnits"):
        read_landmarks(tmp_path / "b.mrk.json")


def test_fcsv_with_its_header_lines(tmp_path):
    rows = "\n".join(f"vtkMRMLMarkupsFiducialNode_{i},{p[0]},{p[1]},{p[2]},0,0,0,1,1,1,0,"
                     f"{label},," for i, (label, p) in enumerate(zip("abc", POINTS, strict=True)))
    for line, system in (("# CoordinateSystem = LPS", "LPS"), ("# CoordinateSystem = 0", "RAS"),
                         ("", "RAS")):  # fmt: skip
        path = tmp_path / "f.fcsv"
        path.write_text("# Markups fiducial file version = 4.13\n" + line + "\n# columns = id,x,"
                        "y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID\n" + rows)
        found = read_landmarks(path)
        assert found.labels == ("a", "b", "c") and found.system == system
        np.testing.assert_array_equal(found.points, POINTS)
    # Columns in another order (the header says where x, y, z and label are).
    path.write_text("# CoordinateSystem = RAS\n# columns = label,z,y,x\nq,3,2,1\n")
    found = read_landmarks(path)
    np.testing.assert_array_equal(found.points, [[1.0, 2.0, 3.0]])


def test_slicer_control_points_without_a_defined_position_are_listed_not_read(tmp_path):
    """Slicer writes a point that is not placed (a template's, or one marked missing) with
    ``"position": ""`` and its ``positionStatus``; no coordinates of it may be used."""
    document = _markups(coordinateUnits=["mm", "UCUM", "millimeter"])  # the coded unit form
    points = document["markups"][0]["controlPoints"]
    points[0]["positionStatus"] = "defined"
    points += [
        {"label": "D", "position": "", "positionStatus": "undefined"},
        {"label": "E", "position": [0.0, 0.0, 0.0], "positionStatus": "missing"},
        {"label": "F", "position": [1.0, 1.0, 1.0], "positionStatus": "preview"},
    ]
    path = tmp_path / "template.mrk.json"
    path.write_text(json.dumps(document))
    found = read_landmarks(path)
    assert found.labels == tuple(LABELS) and found.unplaced == ("D", "E", "F")
    np.testing.assert_array_equal(found.points, POINTS)
    # Another unit in the coded form is refused like the plain one; so is an unknown status.
    document["markups"][0]["coordinateUnits"] = ["um", "UCUM", "micrometer"]
    path.write_text(json.dumps(document))
    with pytest.raises(LandmarkError, match="coordinateUnits"):
        read_landmarks(path)
    document["markups"][0]["coordinateUnits"] = "mm"
    points[1]["positionStatus"] = "placed"
    path.write_text(json.dumps(document))
    with pytest.raises(LandmarkError, match="positionStatus"):
        read_landmarks(path)
    # A file with no placed point at all says so.
    path.write_text(json.dumps({"markups": [{"controlPoints": [
        {"label": "a", "position": "", "positionStatus": "undefined"}]}]}))  # fmt: skip
    with pytest.raises(LandmarkError, match="no placed landmarks"):
        read_landmarks(path)


def test_fcsv_of_slicer_5_with_the_position_status_after_its_named_columns(tmp_path):
    """Slicer 5 appends the position status (0 undefined … 2 defined, 3 missing) and an
    auto-created flag after associatedNodeID; its columns line does not name them."""
    header = ("# Markups fiducial file version = 5.6\n# CoordinateSystem = LPS\n# columns = id,x,"
              "y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID\n")  # fmt: skip
    rows = [
        f"{i},{p[0]},{p[1]},{p[2]},0,0,0,1,1,1,0,{label},,,2,0"
        for i, (label, p) in enumerate(zip("abc", POINTS, strict=True))
    ]
    rows += ["3,0,0,0,0,0,0,1,1,1,0,d,,,0,0", "4,0,0,0,0,0,0,1,1,1,0,e,,,3,0"]
    path = tmp_path / "f.fcsv"
    path.write_text(header + "\n".join(rows) + "\n")
    found = read_landmarks(path)
    assert found.labels == ("a", "b", "c") and found.unplaced == ("d", "e")
    np.testing.assert_array_equal(found.points, POINTS)
    path.write_text(header + rows[0].replace(",2,0", ",7,0") + "\n")
    with pytest.raises(LandmarkError, match="position status"):
        read_landmarks(path)


def test_a_probes_blank_separated_text_and_unlabelled_rows(tmp_path):
    """A probe's or CAD program's export: "label x y z" separated by blanks, or x,y,z rows
    without labels (labelled by their row, "0", "1", …, as a point set is; paired by row)."""
    probe = tmp_path / "probe.txt"
    probe.write_text("# digitised\n" + "".join(f"P{i}  {p[0]}\t{p[1]} {p[2]}\n".replace("\t", " ")
                                               for i, p in enumerate(POINTS)))  # fmt: skip
    found = read_landmarks(probe)
    assert found.labels == ("P0", "P1", "P2") and found.system is None
    np.testing.assert_array_equal(found.points, POINTS)
    plain = tmp_path / "plain.csv"
    plain.write_text("".join(f"{p[0]},{p[1]},{p[2]}\n" for p in POINTS))
    header = tmp_path / "header.csv"
    header.write_text("x,y,z\n" + "".join(f"{p[0]},{p[1]},{p[2]}\n" for p in POINTS + 1))
    a, b = read_landmarks(plain), read_landmarks(header)
    assert a.labels == b.labels == ("0", "1", "2")
    pairs = pair_landmarks(a, b, "LPS")
    np.testing.assert_array_equal(pairs.to - pairs.at, np.ones((3, 3)))
    blanks = tmp_path / "blanks.txt"
    blanks.write_text("1 2\n")
    with pytest.raises(LandmarkError, match="label,x,y,z or x,y,z"):
        read_landmarks(blanks)
    # A header that names its columns otherwise says so (not "'X (mm)' is not a number").
    named = tmp_path / "named.csv"
    named.write_text("Name,X (mm),Y (mm),Z (mm)\nP1,1,2,3\n")
    with pytest.raises(LandmarkError, match=r"header row .*names no x, y and z columns"):
        read_landmarks(named)


def test_slicer_control_points_table_csv_in_either_frame(tmp_path):
    """Markups ▸ export to CSV: label, l,p,s (or r,a,s), defined, selected, visible, locked,
    description; the column names give the frame, defined = 0 an unplaced point."""
    for axes, sign in (("l,p,s", 1), ("r,a,s", -1)):
        rows = [f'"{label}",{p[0] * sign},{p[1] * sign},{p[2]},1,1,1,0,' for label, p in PAIRS]
        path = tmp_path / "table.csv"
        path.write_text(f"label,{axes},defined,selected,visible,locked,description\n"
                        + "\n".join([*rows, "G,0,0,0,0,1,1,0,not yet"]) + "\n")  # fmt: skip
        found = read_landmarks(path)
        assert found.labels == tuple(LABELS) and found.unplaced == ("G",)
        assert found.system == ("LPS" if sign == 1 else "RAS")
        np.testing.assert_array_equal(found.in_frame("LPS"), POINTS)
    # A frame line that contradicts the columns is refused.
    path.write_text("# CoordinateSystem = LPS\nlabel,r,a,s\na,1,2,3\n")
    with pytest.raises(LandmarkError, match="RAS coordinates"):
        read_landmarks(path)


def test_pairing_leaves_out_what_neither_file_places_and_names_what_one_does_not(tmp_path):
    def markups(name, unplaced):
        control = [{"label": label, "position": list(map(float, p))} for label, p in PAIRS]
        control += [
            {"label": label, "position": "", "positionStatus": "undefined"} for label in unplaced
        ]
        path = tmp_path / name
        path.write_text(json.dumps({"markups": [{"controlPoints": control}]}))
        return read_landmarks(path)

    pairs = pair_landmarks(markups("a.mrk.json", ["X"]), markups("b.mrk.json", ["X", "Y"]), "LPS")
    assert pairs.labels == tuple(LABELS) and pairs.unplaced == ("X", "Y")
    placed = markups("c.mrk.json", [])
    document = json.loads((tmp_path / "c.mrk.json").read_text())
    document["markups"][0]["controlPoints"].append({"label": "X", "position": [1.0, 2.0, 3.0]})
    (tmp_path / "c.mrk.json").write_text(json.dumps(document))
    placed = read_landmarks(tmp_path / "c.mrk.json")
    with pytest.raises(LandmarkError, match="not placed in .*a.mrk.json"):
        pair_landmarks(placed, markups("a.mrk.json", ["X"]), "LPS")


def test_csv_and_tsv_with_and_without_header(tmp_path):
    (tmp_path / "a.csv").write_text(landmarks_csv(LABELS, POINTS))
    (tmp_path / "b.csv").write_text("".join(f'"{label}",{p[0]},{p[1]},{p[2]}\n'
                                            for label, p in PAIRS))  # fmt: skip
    (tmp_path / "c.tsv").write_text("x\ty\tz\tlabel\n" + "".join(
        f"{p[0]}\t{p[1]}\t{p[2]}\t{label}\n" for label, p in PAIRS))  # fmt: skip
    for name in ("a.csv", "b.csv", "c.tsv"):
        found = read_landmarks(tmp_path / name)
        assert found.labels == tuple(LABELS) and found.system is None, name
        np.testing.assert_array_equal(found.points, POINTS)
    (tmp_path / "d.csv").write_text(landmarks_csv(LABELS, POINTS, "RAS"))
    assert read_landmarks(tmp_path / "d.csv").system == "RAS"


def test_a_point_set_in_a_mesh_format_is_labelled_by_index(tmp_path):
    pv.PolyData(POINTS).save(tmp_path / "p.vtp")
    found = read_landmarks(tmp_path / "p.vtp")
    assert found.labels == ("0", "1", "2") and found.system == "LPS"
    np.testing.assert_allclose(found.points, POINTS)


def test_mesh_space_reads_the_slicer_header_tag(tmp_path):
    box = pv.Box().triangulate()
    box.save(tmp_path / "plain.stl")
    assert mesh_space(tmp_path / "plain.stl") == "LPS"
    data = bytearray((tmp_path / "plain.stl").read_bytes())
    data[:80] = b"SPACE=RAS".ljust(80, b" ")
    (tmp_path / "ras.stl").write_bytes(bytes(data))
    assert mesh_space(tmp_path / "ras.stl") == "RAS"
    (tmp_path / "ras.obj").write_text("# SPACE=RAS\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert mesh_space(tmp_path / "ras.obj") == "RAS"
    (tmp_path / "late.obj").write_text("v 0 0 0\n# SPACE=RAS\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert mesh_space(tmp_path / "late.obj") == "LPS"  # a comment after the data is no header
    (tmp_path / "ras.ply").write_text("ply\nformat ascii 1.0\ncomment SPACE=RAS\nelement vertex 3"
                                      "\nproperty float x\nproperty float y\nproperty float z\n"
                                      "element face 1\nproperty list uchar int vertex_indices\n"
                                      "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")  # fmt: skip
    assert mesh_space(tmp_path / "ras.ply") == "RAS"
    (tmp_path / "bad.obj").write_text("# SPACE=IJK\nv 0 0 0\n")
    with pytest.raises(LandmarkError, match="unknown coordinate system"):
        mesh_space(tmp_path / "bad.obj")


def test_pairing_by_label_whatever_the_order(tmp_path):
    (tmp_path / "a.csv").write_text(landmarks_csv(LABELS, POINTS))
    (tmp_path / "b.csv").write_text(landmarks_csv(LABELS[::-1], POINTS[::-1] + 1.0))
    pairs = pair_landmarks(read_landmarks(tmp_path / "a.csv"), read_landmarks(tmp_path / "b.csv"),
                           "LPS")  # fmt: skip
    assert pairs.labels == tuple(LABELS)
    np.testing.assert_array_equal(pairs.to - pairs.at, np.ones((3, 3)))
    (tmp_path / "c.csv").write_text(landmarks_csv(LABELS[:2], POINTS[:2]))
    with pytest.raises(LandmarkError, match=r'"C" of .*a.csv is not in .*c.csv'):
        pair_landmarks(read_landmarks(tmp_path / "a.csv"), read_landmarks(tmp_path / "c.csv"),
                       "LPS")  # fmt: skip


def test_written_files_read_back_exactly(tmp_path):
    (tmp_path / "w.mrk.json").write_text(markups_json(LABELS, POINTS, "RAS"))
    back = read_landmarks(tmp_path / "w.mrk.json")
    assert back.system == "RAS" and back.labels == tuple(LABELS)
    np.testing.assert_array_equal(back.points, POINTS)
    (tmp_path / "w.csv").write_text(landmarks_csv(LABELS, POINTS / 3.0, "LPS"))
    np.testing.assert_array_equal(read_landmarks(tmp_path / "w.csv").points, POINTS / 3.0)


BAD_FILES = {
    "unmatched": None,  # pairing: covered above and by the warp CLI test
    "empty label.csv": "a,1,2,3\n ,4,5,6\n",
    "duplicate.csv": "a,1,2,3\na,4,5,6\n",
    "nan.csv": "a,1,nan,3\n",
    "word.csv": "a,1,two,3\n",
    "short row.csv": "label,x,y,z\na,1,2\n",
    "five fields.csv": "a,1,2,3,4\n",
    "no points.csv": "# nothing\n",
    "system.csv": "# CoordinateSystem = IJK\na,1,2,3\n",
    "system.fcsv": "# CoordinateSystem = 2\n# columns = label,x,y,z\na,1,2,3\n",
    "no label column.fcsv": "# columns = id,x,y,z\n1,1,2,3\n",
    "system.mrk.json": json.dumps({"markups": [{"coordinateSystem": "IJK", "controlPoints": [
        {"label": "a", "position": [1, 2, 3]}]}]}),  # fmt: skip
    "nan.mrk.json": '{"markups": [{"controlPoints": [{"label": "a", "position": [1, NaN, 3]}]}]}',
    "huge.mrk.json": '{"markups": [{"controlPoints": [{"label": "a", "position": [1, 1'
                     + "0" * 400 + ', 3]}]}]}',  # fmt: skip
    "two.mrk.json": json.dumps({"markups": [{"controlPoints": [
        {"label": "a", "position": [1, 2]}]}]}),  # fmt: skip
    "bool.mrk.json": json.dumps({"markups": [{"controlPoints": [
        {"label": "a", "position": [1, True, 3]}]}]}),  # fmt: skip
    "label type.mrk.json": json.dumps({"markups": [{"controlPoints": [
        {"label": 7, "position": [1, 2, 3]}]}]}),  # fmt: skip
    "no position.mrk.json": json.dumps({"markups": [{"controlPoints": [{"label": "a"}]}]}),
    "mixed.mrk.json": json.dumps({"markups": [
        {"coordinateSystem": "LPS", "controlPoints": [{"label": "a", "position": [1, 2, 3]}]},
        {"coordinateSystem": "RAS", "controlPoints": [{"label": "b", "position": [1, 2, 3]}]}]}),
    "not markups.mrk.json": "[1, 2, 3]",
    "malformed.mrk.json": '{"markups": [',
    "empty.mrk.json": json.dumps({"markups": []}),
    "binary.csv": b"\xff\xfe\x00a,1,2,3",
    "unknown.xyz": "a 1 2 3\n",
}


@pytest.mark.parametrize("name", [n for n, v in BAD_FILES.items() if v is not None])
def test_every_bad_landmark_file_is_one_sentence(tmp_path, name):
    path = tmp_path / name.replace(" ", "_")
    content = BAD_FILES[name]
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(LandmarkError) as caught:
        read_landmarks(path)
    message = str(caught.value)
    assert "\n" not in message and len(message) < 400 and path.name in message
