"""Landmark files: labelled points in world coordinates, read strictly and written back.

Formats read (``read_landmarks``, by the file name's ending):

- **Slicer Markups JSON** (``.mrk.json``, ``.json``): ``markups[].controlPoints[]`` with
  ``label`` and ``position``; each markup's ``coordinateSystem`` is ``"LPS"`` (the schema's
  default) or ``"RAS"``, its ``coordinateUnits`` ``"mm"`` (the default, also as the coded entry
  ``["mm", "UCUM", …]``; others are refused). A control point whose ``positionStatus`` is not
  ``"defined"`` (``"undefined"``, ``"preview"``, ``"missing"``: a template's point not placed,
  or deliberately absent; Slicer then writes ``"position": ""``) has no position to use: it is
  listed in ``LandmarkSet.unplaced``, not read as a point.
- **Slicer's legacy** ``.fcsv``: ``# CoordinateSystem = LPS | RAS | 0 (RAS) | 1 (LPS)`` (a file
  without that line is RAS, as Slicer wrote them before 4.11) and ``# columns = …`` naming the
  ``x``, ``y``, ``z`` and ``label`` columns (default: Slicer's id,x,y,z,ow,ox,oy,oz,vis,sel,lock,
  label,desc,associatedNodeID). Slicer 5 writes two more fields after ``associatedNodeID`` that
  its columns line does not name, the position status (0 undefined, 1 preview, 2 defined,
  3 missing) and "auto-created"; a point whose status is not 2 is unplaced, as above.
- **CSV / TSV** (``.csv``, ``.tsv``, ``.txt``): rows ``label,x,y,z`` (comma, tab, or blanks
  when a row has neither), with or without a header row naming the columns ``label``, ``x``,
  ``y``, ``z`` (any order, others ignored); rows of ``x,y,z`` alone (or a header without
  ``label``) are labelled by their row, ``"0"``, ``"1"``, …, as a point set is; ``#`` lines are
  comments, and ``# CoordinateSystem = RAS`` (or LPS) there gives the
  frame, else the points are in the mesh's own frame. Slicer's control points table (Markups ▸
  export to CSV: ``label,l,p,s,defined,…`` or ``label,r,a,s,defined,…``) is read with the frame
  its column names give; a row whose ``defined`` is 0 is unplaced.
- **A point set in any mesh format** edgedeform reads: its points, labelled by their index
  (``"0"``, ``"1"``, …), in the frame of that file's ``SPACE=`` tag (LPS without one).

Frames: a mesh is in the frame its header comment names (``SPACE=RAS`` or ``SPACE=LPS``, what
Slicer writes into STL, PLY, OBJ and VTK headers; ``mesh_space``), else LPS, Slicer's default
for models. A point given in the other frame is converted by negating x and y, which is exact
in floating point, so LPS and RAS files of the same points give the same numbers.

Every problem is one ``LandmarkError`` sentence naming the file: no points, an empty or
duplicated label, a coordinate that is not a finite number, an unknown coordinate system or unit,
and (``pair_landmarks``) a label of one file that the other does not have.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from edgedeform.core.errors import EdgeDeformError, LandmarkError, quoted
from edgedeform.core.intake import MESH_EXTENSIONS, read_input_bytes, read_mesh

COORDINATE_SYSTEMS = ("LPS", "RAS")
DEFAULT_MESH_SPACE = "LPS"  # Slicer's default for model files (since 4.11)
MARKUPS_SCHEMA = (
    "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/"
    "Resources/Schema/markups-schema-v1.0.0.json#"
)
FCSV_COLUMNS = ("id", "x", "y", "z", "ow", "ox", "oy", "oz", "vis", "sel", "lock", "label",
                "desc", "associatedNodeID")  # fmt: skip
# Slicer's control point position statuses (vtkMRMLMarkupsNode), in its order: .fcsv stores
# the index, .mrk.json the name; only "defined" has a position to use.
POSITION_STATUSES = ("undefined", "preview", "defined", "missing")
# How tables hold it: (codes of a placed point, every code written, its name, them in words).
FCSV_STATUS = (("", "2"), ("", "0", "1", "2", "3"), "the position status", "0 to 3")
TABLE_DEFINED = (("1", "true"), ("0", "1", "false", "true"), "defined", "0 or 1")  # the table
TABLE_EXTENSIONS = (".csv", ".tsv", ".txt")
LANDMARK_EXTENSIONS = (".mrk.json", ".json", ".fcsv", *TABLE_EXTENSIONS, *MESH_EXTENSIONS)
_SPACE_TAG = re.compile(rb"SPACE\s*=\s*([A-Za-z0-9]+)")
_HEADER_BYTES = 4096  # a mesh's header comment is looked for in its first bytes only


@dataclass(frozen=True)
class LandmarkSet:
    """Labelled points as a file gives them.

    Attributes
    ----------
    labels : tuple of str
        One non-empty, unique label per point, in the file's order.
    points : (n, 3) float64
        The coordinates as written in the file (in ``system``).
    system : {"LPS", "RAS"} or None
        The file's frame; None: the mesh's own frame (CSV without a frame line).
    source : str
        The file, for messages.
    unplaced : tuple of str
        Labels of control points the file lists without a position (Slicer's position status
        undefined, preview or missing), in the file's order.
    """

    labels: tuple[str, ...]
    points: np.ndarray
    system: str | None
    source: str
    unplaced: tuple[str, ...] = ()

    def in_frame(self, frame: str) -> np.ndarray:
        """(n, 3) the points in ``frame`` ("LPS" or "RAS"): x and y negated between the two."""
        return convert(self.points, self.system, frame)

    def positions(self) -> dict[str, np.ndarray]:
        """{label: point (3,)} in the file's frame."""
        return {label: self.points[i] for i, label in enumerate(self.labels)}


def convert(points: np.ndarray, system: str | None, frame: str) -> np.ndarray:
    """Points from ``system`` to ``frame`` (None: already in the frame); LPS ↔ RAS negates x, y."""
    points = np.array(points, dtype=np.float64).reshape(-1, 3)
    if system is not None and system != frame:
        points[:, :2] = -points[:, :2]
    return points


def _fail(source: str, message: str) -> LandmarkError:
    return LandmarkError(f"{source}: {message}")


def _system(value: object, source: str) -> str:
    if isinstance(value, str) and value.strip().upper() in COORDINATE_SYSTEMS:
        return value.strip().upper()
    raise _fail(source, f"unknown coordinate system {quoted(value)} (use LPS or RAS).")


def mesh_space(path: str | os.PathLike) -> str:
    """The frame of a mesh file: its header comment's ``SPACE=RAS`` / ``SPACE=LPS``, else LPS.

    The tag is looked for where each format keeps comments: a binary STL's 80-byte header or an
    ASCII STL's ``solid`` line, a PLY's ``comment`` lines, the ``#`` lines an OBJ or OFF starts
    with, a legacy VTK's title line, a VTP's first bytes. Another value is refused.
    """
    path = Path(path)
    data = read_input_bytes(path)[:_HEADER_BYTES]
    suffix = path.suffix.lower()
    if suffix == ".stl":
        header = data[:80] if not data.lstrip()[:5].lower() == b"solid" else data.split(b"\n")[0]
    elif suffix == ".ply":
        header = b"\n".join(line for line in data.split(b"end_header")[0].split(b"\n")
                            if line.strip().startswith(b"comment"))  # fmt: skip
    elif suffix in (".obj", ".off"):
        lines = []
        for line in data.split(b"\n"):
            if line.strip() and not line.lstrip().startswith(b"#"):
                if suffix == ".obj" or not line.strip().upper().endswith(b"OFF"):
                    break
            lines.append(line)
        header = b"\n".join(lines)
    elif suffix == ".vtk":
        header = b"\n".join(data.split(b"\n")[1:2])
    else:
        header = data
    match = _SPACE_TAG.search(header)
    if match is None:
        return DEFAULT_MESH_SPACE
    return _system(match.group(1).decode("ascii", "replace"), f"{path} (its SPACE= tag)")


def _checked(labels: Sequence[object], points, system: str | None, source: str,
             unplaced: Sequence[object] = ()) -> LandmarkSet:  # fmt: skip
    """The common rules: some points, labels non-empty and unique (``unplaced`` ones too),
    coordinates finite."""
    if not labels:
        if unplaced:
            raise _fail(source, f"holds no placed landmarks (its {len(unplaced)} control "
                                "points have no defined position).")  # fmt: skip
        raise _fail(source, "holds no landmarks.")
    seen: set[str] = set()
    clean, clean_unplaced = [], []
    for label, out in [(label, clean) for label in labels] + [
        (label, clean_unplaced) for label in unplaced
    ]:
        text = label.strip() if isinstance(label, str) else None
        if not text:
            raise _fail(source, f"a landmark has an empty label ({quoted(label)}).")
        if text in seen:
            raise _fail(source, f"the label {quoted(text)} is given twice.")
        seen.add(text)
        out.append(text)
    values = np.empty((len(clean), 3))
    for i, (label, point) in enumerate(zip(clean, points, strict=True)):
        if not isinstance(point, (list, tuple, np.ndarray)) or len(point) != 3:
            raise _fail(source, f"the position of {quoted(label)} must be three numbers.")
        for a, value in enumerate(point):
            number = None
            if not isinstance(value, (bool, np.bool_)) and isinstance(
                value, (int, float, np.floating, np.integer)
            ):
                try:
                    number = float(value)
                except OverflowError:  # a 400-digit integer
                    number = None
            if number is None or not math.isfinite(number):
                raise _fail(source, f"the position of {quoted(label)} has {quoted(value)}, "
                                    "not a finite number.")  # fmt: skip
            values[i, a] = number
    return LandmarkSet(tuple(clean), values, system, source, tuple(clean_unplaced))


def _text(path: Path, source: str) -> str:
    try:
        return read_input_bytes(path).decode("utf-8-sig")
    except UnicodeDecodeError:
        raise _fail(source, "is not UTF-8 text.") from None


def _is_number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


def _number(word: str, label: str, source: str) -> float:
    try:
        value = float(word)
    except ValueError:
        raise _fail(source, f"the position of {quoted(label)} has {quoted(word)}, "
                            "not a finite number.") from None  # fmt: skip
    return value  # NaN and infinity are refused by _checked, with the label


def read_markups(path: Path, source: str) -> LandmarkSet:
    """A Slicer Markups JSON file (``markups[].controlPoints[].{label, position}``)."""
    try:
        document = json.loads(_text(path, source))
    except json.JSONDecodeError as exc:
        raise _fail(source, f"malformed JSON at line {exc.lineno}, column {exc.colno}.") from None
    except (ValueError, RecursionError) as exc:
        raise _fail(source, f"unreadable JSON ({exc.__class__.__name__}).") from None
    markups = document.get("markups") if isinstance(document, dict) else None
    if not isinstance(markups, list):
        raise _fail(source, 'not a Slicer markups file (needs a "markups" list).')
    labels: list = []
    points: list = []
    unplaced: list = []
    systems = set()
    for markup in markups:
        if not isinstance(markup, dict):
            raise _fail(source, 'each entry of "markups" must be an object.')
        systems.add(_system(markup.get("coordinateSystem", "LPS"), source))
        units = markup.get("coordinateUnits", "mm")
        # The schema's coded form: [code value, coding scheme, meaning], e.g. ["mm", "UCUM", …].
        coded = isinstance(units, list) and len(units) == 3 and units[1:2] == ["UCUM"]
        if (units[0] if coded else units) != "mm":
            raise _fail(source, f"coordinateUnits {quoted(units)} is not supported (only mm).")
        control = markup.get("controlPoints", [])
        if not isinstance(control, list):
            raise _fail(source, '"controlPoints" must be a list.')
        for point in control:
            if not isinstance(point, dict):
                raise _fail(source, "each control point must be an object.")
            label = point.get("label")
            status = point.get("positionStatus", "defined")  # absent: defined (Slicer's rule)
            if status not in POSITION_STATUSES:
                raise _fail(source, f"the control point {quoted(label)} has positionStatus "
                                    f"{quoted(status)} (Slicer writes "
                                    f"{', '.join(POSITION_STATUSES)}).")  # fmt: skip
            if status != "defined":
                unplaced.append(label)
                continue
            if "position" not in point:
                raise _fail(source, f"the control point {quoted(label)} has no position.")
            labels.append(label)
            points.append(point["position"])
    if len(systems) > 1:
        raise _fail(source, "its markups mix the LPS and RAS coordinate systems.")
    return _checked(labels, points, systems.pop() if systems else "LPS", source, unplaced)


def _comment_value(line: str, key: str) -> str | None:
    match = re.match(rf"#\s*{key}\s*=\s*(.*)$", line.strip(), re.IGNORECASE)
    return match.group(1).strip() if match else None


def read_fcsv(path: Path, source: str) -> LandmarkSet:
    """Slicer's legacy fiducial CSV (``.fcsv``)."""
    system, columns = "RAS", list(FCSV_COLUMNS)
    rows = []
    for line in _text(path, source).splitlines():
        if line.lstrip().startswith("#"):
            value = _comment_value(line, "CoordinateSystem")
            if value is not None:
                system = {"0": "RAS", "1": "LPS"}.get(value, value)
                system = _system(system, source)
            value = _comment_value(line, "columns")
            if value is not None:
                columns = [c.strip() for c in value.split(",")]
        elif line.strip():
            rows.append(line)
    missing = [c for c in ("x", "y", "z", "label") if c not in columns]
    if missing:
        raise _fail(source, f"its columns line has no {quoted(missing[0])} column.")
    # Slicer 5's position status, the field after associatedNodeID that the columns line
    # leaves out.
    status = (len(columns), *FCSV_STATUS) if columns[-1] == "associatedNodeID" else None
    return _table_rows(rows, ",", columns, system, source, status)


def _split(rows: Sequence[str], delimiter: str | None) -> list[list[str]]:
    """The fields of each row: CSV rules for a delimiter, runs of blanks for None."""
    if delimiter is None:
        return [row.split() for row in rows]
    return list(csv.reader(io.StringIO("\n".join(rows)), delimiter=delimiter))


def _table_rows(rows, delimiter, columns, system, source, status=None) -> LandmarkSet:
    """Landmarks from data rows whose fields ``columns`` names (x, y, z, and label unless the
    points are labelled by their row, "0", "1", …). ``status``: (the field of Slicer's position
    status, *``FCSV_STATUS`` or ``TABLE_DEFINED``), rows whose status is not placed unplaced."""
    index = {name: columns.index(name) for name in ("label", "x", "y", "z") if name in columns}
    labels, points, unplaced = [], [], []
    for number, row in enumerate(_split(rows, delimiter), start=1):
        if len(row) <= max(index.values()):
            raise _fail(source, f"data row {number} has {len(row)} fields, fewer than the "
                                f"{max(index.values()) + 1} its columns need.")  # fmt: skip
        label = row[index["label"]] if "label" in index else str(number - 1)
        if status is not None and len(row) > status[0]:
            field, placed, written, name, expected = status
            code = row[field].strip().lower()
            if code not in written:
                raise _fail(source, f"data row {number} has {name} {quoted(code)} (Slicer "
                                    f"writes {expected}).")  # fmt: skip
            if code not in placed:  # not defined: its coordinates are not a position
                unplaced.append(label)
                continue
        labels.append(label)
        points.append([_number(row[index[a]].strip(), label.strip(), source) for a in "xyz"])
    return _checked(labels, points, system, source, unplaced)


def read_table(path: Path, source: str) -> LandmarkSet:
    """CSV, TSV or blank-separated rows ``label,x,y,z`` or ``x,y,z``, with or without a header
    row; Slicer's control points table (see the module docstring)."""
    system = None
    rows = []
    for line in _text(path, source).splitlines():
        if line.lstrip().startswith("#"):
            value = _comment_value(line, "CoordinateSystem")
            if value is not None:
                system = _system(value, source)
        elif line.strip():
            rows.append(line)
    if not rows:
        raise _fail(source, "holds no landmarks.")
    # Tab, else comma, else blanks (a probe's or CAD program's "x y z" text).
    delimiter = next((d for d in ("\t", ",") if d in rows[0]), None)
    first = _split(rows[:1], delimiter)[0]
    names = [c.strip().lower() for c in first]
    # Slicer's control points table (Markups ▸ Export to CSV): label, l,p,s (LPS) or r,a,s (RAS),
    # defined, selected, visible, locked, description; the column names give the frame.
    for axes, frame in (("lps", "LPS"), ("ras", "RAS")):
        if {"label", *axes} <= set(names) and not {"x", "y", "z"} & set(names):
            if system is not None and system != frame:
                raise _fail(source, f"its columns {','.join(axes)} are {frame} coordinates, but "
                                    f"its CoordinateSystem line says {system}.")  # fmt: skip
            system = frame
            names = [dict(zip(axes, "xyz", strict=True)).get(name, name) for name in names]
    if {"x", "y", "z"} <= set(names):  # a header row (with a label column, or by row)
        status = (names.index("defined"), *TABLE_DEFINED) if "defined" in names else None
        return _table_rows(rows[1:], delimiter, names, system, source, status)
    if not any(_is_number(word) for word in first):  # a header row, without x, y, z
        raise _fail(source, f"its header row ({', '.join(quoted(w) for w in first[:6])}) names "
                            "no x, y and z columns (label is optional).")  # fmt: skip
    if len(first) == 3:  # x,y,z rows: labelled by their row, as a point set is
        return _table_rows(rows, delimiter, ["x", "y", "z"], system, source)
    if len(first) != 4:
        raise _fail(source, f"rows must be label,x,y,z or x,y,z (the first has {len(first)} "
                            "fields), or give a header row naming those columns.")  # fmt: skip
    return _table_rows(rows, delimiter, ["label", "x", "y", "z"], system, source)


def read_point_set(path: Path, source: str) -> LandmarkSet:
    """The points of a mesh file, labelled "0", "1", … in the frame of its SPACE= tag."""
    points = np.asarray(read_mesh(path).points, dtype=np.float64).reshape(-1, 3)
    labels = [str(i) for i in range(len(points))]
    return _checked(labels, list(points), mesh_space(path), source)


def read_landmarks(path: str | os.PathLike) -> LandmarkSet:
    """Read a landmark file of any supported format (see the module docstring)."""
    path = Path(path)
    source = " ".join(str(path).split())[:240]
    name = path.name.lower()
    try:
        if name.endswith(".json"):
            return read_markups(path, source)
        if name.endswith(".fcsv"):
            return read_fcsv(path, source)
        if name.endswith(TABLE_EXTENSIONS):
            return read_table(path, source)
        if name.endswith(MESH_EXTENSIONS):
            return read_point_set(path, source)
    except LandmarkError:
        raise
    except EdgeDeformError as exc:  # the mesh reader's sentence, as a landmark file's
        raise LandmarkError(str(exc)) from None
    raise LandmarkError(
        f"{source} is not a landmark file; use one of {', '.join(LANDMARK_EXTENSIONS)}."
    )


@dataclass(frozen=True)
class LandmarkPairs:
    """Landmarks paired by label: where each is (``at``) and where it goes (``to``), both in the
    mesh's frame, in the order of the source file; ``unplaced``: the labels listed without a
    position (in either file, and placed in neither; left out)."""

    labels: tuple[str, ...]
    at: np.ndarray
    to: np.ndarray
    unplaced: tuple[str, ...] = ()


def pair_landmarks(source: LandmarkSet, target: LandmarkSet, frame: str) -> LandmarkPairs:
    """Pair the points of two files by label, in ``frame`` (the mesh's, ``mesh_space``).

    Every placed label must be placed in both files (LandmarkError naming the first that is
    not, and saying so when the other file lists it unplaced); a label placed in neither is
    left out (``LandmarkPairs.unplaced``).
    """

    def absent(label: str, here: LandmarkSet, there: LandmarkSet) -> LandmarkError:
        if label in there.unplaced:
            return LandmarkError(f"the landmark {quoted(label)} of {here.source} is not placed "
                                 f"in {there.source} (its position status there is not "
                                 "defined); place it, or leave it unplaced in both.")  # fmt: skip
        return LandmarkError(f"the landmark {quoted(label)} of {here.source} is not in "
                             f"{there.source}.")  # fmt: skip

    target_index = {label: i for i, label in enumerate(target.labels)}
    for label in source.labels:
        if label not in target_index:
            raise absent(label, source, target)
    extra = [label for label in target.labels if label not in set(source.labels)]
    if extra:
        raise absent(extra[0], target, source)
    order = [target_index[label] for label in source.labels]
    unplaced = tuple(dict.fromkeys(source.unplaced + target.unplaced))  # either file's, once
    return LandmarkPairs(source.labels, source.in_frame(frame), target.in_frame(frame)[order],
                         unplaced)  # fmt: skip


def markups_json(labels: Sequence[str], points: np.ndarray, system: str) -> str:
    """A Slicer Markups JSON document (one point list) for ``points`` given in ``system``."""
    control = [{"id": str(i + 1), "label": label, "position": [float(c) for c in point]}
               for i, (label, point) in enumerate(zip(labels, points, strict=True))]  # fmt: skip
    document = {"@schema": MARKUPS_SCHEMA, "markups": [{
        "type": "Fiducial", "coordinateSystem": system, "coordinateUnits": "mm",
        "controlPoints": control}]}  # fmt: skip
    return json.dumps(document, indent=2) + "\n"


def landmarks_csv(labels: Sequence[str], points: np.ndarray, system: str | None = None) -> str:
    """CSV text ``label,x,y,z`` with a header (and the frame as a comment when given)."""
    out = io.StringIO()
    if system:
        out.write(f"# CoordinateSystem = {system}\n")
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["label", "x", "y", "z"])
    for label, point in zip(labels, points, strict=True):
        writer.writerow([label, *(repr(float(c)) for c in point)])
    return out.getvalue()
