"""Regression checks that CI systems and people read (issue 19), and PNG baselines that are
compared correctly or refused (issue 21).

- the image tolerance's two calibration cases on the sample bar at 800 x 600: the unchanged
  session drawn by Mesa's other software rasteriser (softpipe) passes, every handle target moved
  by 0.5 % of the bar's length fails;
- ``check --batch --junit-xml --report`` on an unchanged case, a moved case and a case whose
  baseline was made at another size: exit 1, the XML valid against ``tests/junit.xsd`` and read
  by junitparser, the report rendered by a real headless Chromium (Debian's ``chromium``) with
  every case and every image decoded, no baseline changed; one screenshot of a report against
  ``tests/baselines/check_report.png``;
- metadata round trips and mismatch messages, ``--update-baselines``, mesh-only checks,
  interrupted report writing, a report folder of the user's refused;
- baselines of every PNG colour type, and hostile PNG sizes refused from the header.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
from conftest import BASELINES, FAILED_DIR, bumpy_sphere, edgedeform, one_line_error
from edgedeform.app.checks import report as report_module
from edgedeform.app.checks.images import (
    PNG_SIGNATURE,
    ImageError,
    ImageTolerance,
    image_difference,
    read_png,
    read_rgb,
)
from edgedeform.app.checks.regression import CheckResult, Planned
from edgedeform.app.cli import main
from edgedeform.core.intake import read_mesh
from edgedeform.core.output import write_mesh
from PIL import Image

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
SCHEMA = Path(__file__).resolve().parent / "junit.xsd"
SMALL = ["--size", "160", "120"]


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def no_temporaries(*folders: Path) -> None:
    for folder in folders:
        left = [p.name for p in folder.iterdir() if p.name.startswith(".edgedeform")]
        assert not left, left


# -- the sample bar at the default size: calibration and the "done when" batch -----------------


@pytest.fixture(scope="module")
def bar(tmp_path_factory):
    """The demo's bent sample bar: same.json (+ same.png, 800 x 600), moved.json (every handle
    target moved by 0.5 % of the bar's length; moved.png is the unchanged baseline) and
    bigger.json (the same session; its baseline bigger.png rendered at 640 x 480)."""
    from edgedeform.app.commands.demo import bend_session
    from edgedeform.app.paths import SAMPLES
    from edgedeform.core.session import save_session

    folder = tmp_path_factory.mktemp("bar")
    (folder / "meshes").mkdir()
    mesh = shutil.copyfile(SAMPLES / "bar.ply", folder / "meshes" / "bar.ply")  # copies travel
    deformer, session = bend_session(mesh, 45.0)
    save_session(session, folder / "same.json")
    save_session(session, folder / "bigger.json")
    length = float(np.ptp(deformer.rest_positions, axis=0).max())
    document = json.loads((folder / "same.json").read_text())
    for handle in document["moved"]:
        handle["to"][2] += 0.005 * length
    (folder / "moved.json").write_text(json.dumps(document, indent=2))
    assert main(["render", str(folder / "same.json"), "-o", str(folder / "same.png")]) == 0
    shutil.copyfile(folder / "same.png", folder / "moved.png")
    assert main(["render", str(folder / "bigger.json"), "-o", str(folder / "bigger.png"),
                 "--size", "640", "480"]) == 0  # fmt: skip
    return folder


def test_another_rasteriser_passes_and_a_half_percent_move_fails(bar, tmp_path):
    """The two calibration cases of the default tolerance (docs/QUALITY.md)."""
    kept = tmp_path / "softpipe.png"
    done = edgedeform("check", bar / "same.json", "-o", kept, "--json",
                      env={"GALLIUM_DRIVER": "softpipe"})  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    softpipe = CheckResult.from_json(done.stdout.strip().splitlines()[-1])
    assert softpipe.status == "pass"
    # The other rasteriser really drew other pixels (along every silhouette) ...
    different = np.abs(read_rgb(kept).astype(int) - read_rgb(bar / "same.png")).max(axis=2)
    assert (different > 16).sum() > 500
    # ... which the tolerance forgives, with room to spare.
    assert softpipe.changed < softpipe.max_changed / 4 and softpipe.region < softpipe.max_region
    done = edgedeform("check", bar / "moved.json", "--baseline", bar / "moved.png", "--json",
                      "--diff-dir", tmp_path / "diffs")  # fmt: skip
    assert done.returncode == 1, done.stdout + done.stderr
    moved = CheckResult.from_json(done.stdout.strip().splitlines()[-1])
    assert moved.changed > 2 * moved.max_changed and moved.region > 2 * moved.max_region
    assert any("the session changed since the baseline was made" in n for n in moved.notes)


def chromium(url: str, *flags: str, profile: Path) -> subprocess.CompletedProcess:
    """Debian's Chromium, headless, on a file:// URL (no network is used or needed)."""
    if CHROMIUM is None:
        pytest.fail("chromium is not installed (make setup installs Debian's chromium)")
    command = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
               "--no-first-run", "--disable-extensions", f"--user-data-dir={profile}",
               "--virtual-time-budget=10000", *flags, url]  # fmt: skip
    env = dict(os.environ, HOME=str(profile))
    return subprocess.run(command, capture_output=True, text=True, timeout=180, env=env)


def rendered_cases(index: Path, profile: Path) -> dict[str, dict]:
    """What Chromium made of a report: {case: {"status", "images": {role: data-loaded}}}."""
    done = chromium(index.as_uri(), "--dump-dom", profile=profile)
    assert done.returncode == 0, done.stderr[-2000:]
    dom = done.stdout
    cases = {}
    for section in re.findall(r'<section class="case[^>]*>.*?</section>', dom, re.S):
        name = re.search(r'data-name="([^"]*)"', section).group(1)
        status = re.search(r'data-status="([^"]*)"', section).group(1)
        images = {}
        for tag in re.findall(r"<img [^>]*>", section):
            role = re.search(r'data-role="([^"]*)"', tag).group(1)
            loaded = re.search(r'data-loaded="([^"]*)"', tag)
            images[role] = loaded.group(1) if loaded else None
        cases[name] = {"status": status, "images": images}
    return cases


@pytest.mark.slow
def test_batch_junit_and_report_on_the_three_cases(bar, tmp_path):
    """The issue's "done when": an unchanged case, one moved by 0.5 %, one whose baseline was
    rendered at another size."""
    import junitparser
    import xmlschema

    folder = tmp_path / "cases"
    shutil.copytree(bar, folder)
    before = {p.name: digest(p) for p in folder.iterdir() if p.is_file()}
    xml, out = tmp_path / "r.xml", tmp_path / "out"
    done = edgedeform("check", "--batch", folder, "--junit-xml", xml, "--report", out,
                      "--jobs", "2")  # fmt: skip
    assert done.returncode == 1, done.stdout + done.stderr
    assert "Traceback" not in done.stderr
    # The XML: valid, three testcases, only the moved one failing, with its numbers.
    xmlschema.XMLSchema(str(SCHEMA)).validate(str(xml))
    suite = next(iter(junitparser.JUnitXml.fromfile(str(xml))))
    assert (suite.tests, suite.failures, suite.errors) == (3, 1, 0)
    outcomes = {case.name: [type(r).__name__ for r in case.result] for case in suite}
    assert outcomes == {"bigger": [], "moved": ["Failure"], "same": []}
    assert {case.classname for case in suite} == {"cases"}
    failure = next(iter(next(c for c in suite if c.name == "moved").result))
    assert "% of the pixels changed (at most 0.02 %)" in failure.message
    assert "handles: largest residual" in failure.text
    # The report, as Chromium shows it: every case, every image decoded at its size.
    cases = rendered_cases(out / "index.html", tmp_path / "profile")
    assert {n: c["status"] for n, c in cases.items()} == {
        "bigger": "pass", "moved": "fail", "same": "pass"}  # fmt: skip
    for name, case in cases.items():
        size = "640x480" if name == "bigger" else "800x600"
        assert case["images"] == dict.fromkeys(("baseline", "actual", "diff"), size), name
    html = (out / "index.html").read_text()
    assert html.index('id="case-moved"') < html.index('id="case-bigger"')  # failures first
    assert "http://" not in html and "https://" not in html  # nothing from the network
    # Nothing of the user's changed; the failed case's three pictures beside the baselines.
    after = {p.name: digest(p) for p in folder.iterdir() if p.name in before}
    assert (folder / "meshes" / "bar.ply").read_bytes() == (bar / "meshes" / "bar.ply").read_bytes()
    assert after == before
    assert sorted(set(p.name for p in folder.iterdir()) - set(before)) == [
        "meshes", "moved.actual.png", "moved.baseline.png", "moved.diff.png"]  # fmt: skip
    no_temporaries(folder, tmp_path)


# -- a report screenshot against its baseline ---------------------------------------------------


def synthetic_plans(folder: Path) -> list[Planned]:
    """Three cases with drawn (not rendered) pictures, so the page is the same everywhere."""
    from edgedeform.app.checks.images import diff_picture, write_rgb

    h, w = 120, 160
    y, x = np.mgrid[:h, :w]
    base = np.dstack([np.full((h, w), 245), 200 - y // 2, 120 + x // 3]).astype(np.uint8)
    base[30:90, 40:120] = (200, 150, 90)
    moved = base.copy()
    moved[30:90, 40:120] = base[0, 0]
    moved[34:94, 46:126] = (200, 150, 90)
    plans = []
    for name, status, actual in (("bend", "pass", base), ("twist", "fail", moved),
                                 ("broken", "error", None)):  # fmt: skip
        files = {}
        result = CheckResult(name, status, seconds=1.5)
        if actual is not None:
            diff = image_difference(actual, base, 16)
            result.changed, result.region = diff.changed, diff.region
            result.max_distance, result.mean_distance = 2e-6, 1e-6
            result.handle_residual, result.handles = 1.2e-4, 12
            result.camera, result.size = "iso", [w, h]
            for role, pixels in (("baseline", base), ("render", actual),
                                 ("diff", diff_picture(actual, diff))):  # fmt: skip
                files[role] = folder / f"{name}.{role}.png"
                write_rgb(files[role], pixels, {})
        else:
            result.message = "the baseline broken.png does not exist"
        if status == "fail":
            result.notes = ["the session changed since the baseline was made"]
        plans.append(Planned(result, files, folder))
    return plans


def test_the_report_filters_by_status_in_the_browser(tmp_path):
    report = tmp_path / "report"
    report.mkdir()
    report_module.write_report(report, synthetic_plans(tmp_path), {"command": "x"})
    index = report / "index.html"
    cases = rendered_cases(index, tmp_path / "profile")
    assert [c["status"] for c in cases.values()] == ["fail", "error", "pass"]  # failures first
    done = chromium(index.as_uri() + "#show=fail,error", "--dump-dom", profile=tmp_path / "p2")
    hidden = dict(re.findall(r'<section class="case [^"]*" id="case-(\w+)"[^>]*?( hidden="")?>',
                             done.stdout))  # fmt: skip
    assert hidden == {"twist": "", "broken": "", "bend": ' hidden=""'}, done.stdout[-3000:]


def test_report_screenshot_matches_its_baseline(tmp_path):
    """One screenshot of a report in Chromium at a laptop's 1280 x 900, against a saved picture
    (same measure and default tolerance as the checks; EDGEDEFORM_RESET_BASELINES=1 rewrites)."""
    report = tmp_path / "report"
    report.mkdir()
    context = {"command": "edgedeform check --batch cases/ --report out/", "edgedeform": "0.1.0",
               "machine": "test machine"}  # fmt: skip
    report_module.write_report(report, synthetic_plans(tmp_path), context)
    baseline = BASELINES / "check_report.png"
    shot = tmp_path / "shot.png"
    # Up to three shots: on a loaded machine headless Chromium has been seen to capture before
    # the last sections were painted (a harness race; the page itself is static).
    for _attempt in range(3):
        done = chromium((report / "index.html").as_uri(), f"--screenshot={shot}",
                        "--window-size=1280,900", "--run-all-compositor-stages-before-draw",
                        profile=tmp_path / "profile")  # fmt: skip
        assert done.returncode == 0 and shot.is_file(), done.stderr[-2000:]
        if os.environ.get("EDGEDEFORM_RESET_BASELINES") == "1":
            shutil.copyfile(shot, baseline)
        assert baseline.is_file(), f"{baseline} is missing (EDGEDEFORM_RESET_BASELINES=1 makes it)"
        difference = image_difference(read_rgb(shot), read_rgb(baseline), ImageTolerance.colour)
        if difference.passes(ImageTolerance()):
            break
    if not difference.passes(ImageTolerance()):
        FAILED_DIR.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(shot, FAILED_DIR / "check_report.png")
    assert difference.passes(ImageTolerance()), (difference.changed, difference.region)
    # The comparison can fail: the same page without its failing case is another picture.
    other = tmp_path / "other"
    other.mkdir()
    report_module.write_report(other, synthetic_plans(tmp_path)[:1], context)
    shot2 = tmp_path / "shot2.png"
    chromium((other / "index.html").as_uri(), f"--screenshot={shot2}", "--window-size=1280,900",
             "--run-all-compositor-stages-before-draw", profile=tmp_path / "profile")  # fmt: skip
    assert not image_difference(read_rgb(shot2), read_rgb(baseline), 16).passes(ImageTolerance())


# -- small cases: metadata, updates, mesh-only, interruptions ----------------------------------


@pytest.fixture
def sphere(tmp_path):
    """bend.json on a small sphere with bend.png (160 x 120) and bend.ref.ply; changed.json
    (one target moved) with the same baseline and reference."""
    from edgedeform.core import Deformer
    from edgedeform.core.session import save_session, session_from_deformer

    (tmp_path / "meshes").mkdir()
    mesh_path = write_mesh(bumpy_sphere(3), tmp_path / "meshes" / "sphere.ply")
    d = Deformer(read_mesh(mesh_path), nodes=40)
    d.fix(d.node_vertex_ids[:4])
    d.move({int(d.node_vertex_ids[30]): d.rest_positions[30] * 1.5})
    session = save_session(session_from_deformer(d, mesh_path), tmp_path / "bend.json")
    assert main(["render", str(session), "-o", str(tmp_path / "bend.png"), *SMALL]) == 0
    assert main(["deform", str(session), "-o", str(tmp_path / "bend.ref.ply")]) == 0
    document = json.loads(session.read_text())
    document["moved"][0]["to"][2] += 0.3
    (tmp_path / "changed.json").write_text(json.dumps(document))
    shutil.copyfile(tmp_path / "bend.png", tmp_path / "changed.png")
    shutil.copyfile(tmp_path / "bend.ref.ply", tmp_path / "changed.ref.ply")
    return tmp_path


def test_render_writes_how_it_was_made_and_check_uses_it(sphere, capfd):
    from edgedeform import __version__

    front = sphere / "front.png"
    assert main(["render", str(sphere / "bend.json"), "-o", str(front), "--camera", "front",
                 "--size", "120", "90"]) == 0  # fmt: skip
    assert read_png(front).metadata == {
        "camera": "front", "size": "120x90", "version": __version__, "role": "baseline",
        "session_sha256": digest(sphere / "bend.json")}  # fmt: skip
    capfd.readouterr()
    # check renders with the baseline's camera and size: no --camera needed.
    assert main(["check", str(sphere / "bend.json"), "--baseline", str(front), "--json"]) == 0
    result = CheckResult.from_json(capfd.readouterr().out.strip())
    assert (result.camera, result.size, result.changed, result.notes) == ("front", [120, 90], 0.0,
                                                                          [])  # fmt: skip
    # A --camera that contradicts the baseline's is named, in one line.
    status = main(["check", str(sphere / "bend.json"), "--baseline", str(front), "--camera", "iso"])
    one_line_error(status, capfd, "--camera iso differs from the baseline's camera front")
    # A baseline without metadata (the same pixels, text chunks dropped) is drawn iso: it fails,
    # and the failure says why that may be.
    bare = sphere / "bare.png"
    Image.open(front).save(bare)
    assert read_png(bare).metadata == {}
    assert main(["check", str(sphere / "bend.json"), "--baseline", str(bare)]) == 1
    out = capfd.readouterr().out
    assert "note: the baseline carries no edgedeform metadata" in out and "--camera" in out
    assert main(["check", str(sphere / "bend.json"), "--baseline", str(bare),
                 "--camera", "front"]) == 0  # fmt: skip
    # A session edited since its baseline: the failure names it.
    assert main(["check", str(sphere / "changed.json"), "--baseline", str(front)]) == 1
    out = capfd.readouterr().out
    assert re.search(r"note: the session changed since the baseline was made \(SHA-256 \w{12}…",
                     out)  # fmt: skip
    # A baseline resized since it was rendered (text chunks kept): the failure says so. Squashed
    # to another aspect, so that it differs from a rendering at its new size whatever the shape
    # (scaled to 100x75, the same aspect, it passed or failed by the shape of the bend).
    resized = sphere / "resized.png"
    Image.open(front).resize((120, 60)).save(resized, pnginfo=_text_of(front))
    assert main(["check", str(sphere / "bend.json"), "--baseline", str(resized)]) == 1
    assert "note: the baseline was rendered at 120x90 but is 120x60" in capfd.readouterr().out
    # The diff files carry their role, so only they are ever removed as stale.
    assert read_png(sphere / "changed.diff.png").metadata["role"] == "diff"
    assert read_png(sphere / "changed.actual.png").metadata["role"] == "render"
    assert read_png(sphere / "changed.baseline.png").metadata["role"] == "baseline-copy"


def _text_of(path: Path):
    from PIL.PngImagePlugin import PngInfo

    info = PngInfo()
    for key, value in read_png(path).text.items():
        info.add_text(key, value)
    return info


def test_diff_dir_gets_three_pictures_and_loses_them_when_the_case_passes(sphere, tmp_path):
    diffs = sphere / "diffs"
    argv = ["check", str(sphere / "changed.json"), "--diff-dir", str(diffs)]
    assert main(argv) == 1
    names = ["changed.actual.png", "changed.baseline.png", "changed.diff.png"]
    assert sorted(p.name for p in diffs.iterdir()) == names
    assert digest(diffs / "changed.actual.png") != digest(sphere / "changed.png")
    copy = read_rgb(diffs / "changed.baseline.png")
    assert np.array_equal(copy, read_rgb(sphere / "changed.png"))
    mine = diffs / "notes.png"  # a file of the user's, named like nothing of ours
    shutil.copyfile(sphere / "bend.png", mine)
    (sphere / "changed.json").write_text((sphere / "bend.json").read_text())  # fixed again
    assert main(argv) == 0
    assert sorted(p.name for p in diffs.iterdir()) == ["notes.png"]
    # A NAME.diff.png edgedeform did not write is left alone.
    shutil.copyfile(sphere / "bend.png", diffs / "changed.diff.png")
    assert main(argv) == 0 and (diffs / "changed.diff.png").is_file()


def test_update_baselines_rewrites_only_the_changed_cases(sphere, capfd):
    before = {n: digest(sphere / n) for n in ("bend.png", "bend.ref.ply", "changed.png",
                                              "changed.ref.ply")}  # fmt: skip
    status = main(["check", "--batch", str(sphere), "--engine", "threads", "--jobs", "2",
                   "--update-baselines"])  # fmt: skip
    out = capfd.readouterr().out
    assert status == 0, out
    assert "changed: baseline updated:" in out and "bend: baseline updated" not in out
    assert digest(sphere / "bend.png") == before["bend.png"]
    assert digest(sphere / "bend.ref.ply") == before["bend.ref.ply"]
    assert digest(sphere / "changed.png") != before["changed.png"]
    assert digest(sphere / "changed.ref.ply") != before["changed.ref.ply"]
    assert read_png(sphere / "changed.png").metadata["session_sha256"] == digest(
        sphere / "changed.json")  # fmt: skip
    no_temporaries(sphere)
    # The rewritten baselines are this run's results: the next check passes, nothing to update.
    assert main(["check", "--batch", str(sphere), "--engine", "threads", "--jobs", "2"]) == 0
    assert "0 failed" in capfd.readouterr().out


def test_mesh_only_checks(sphere, capfd):
    (sphere / "changed.png").unlink()
    (sphere / "bend.png").unlink()
    assert main(["check", str(sphere / "bend.json"), "--json"]) == 0
    result = CheckResult.from_json(capfd.readouterr().out.strip())
    assert result.changed is None and result.max_distance == 0.0 and result.camera is None
    assert main(["check", str(sphere / "changed.json"), "--reference-mesh",
                 str(sphere / "bend.ref.ply")]) == 1  # fmt: skip
    out = capfd.readouterr().out
    assert "vertex distance" in out and "TOO HIGH" in out and "image:" not in out
    assert not list(sphere.glob("*.diff.png"))
    # Neither picture nor mesh: nothing to check against, in one line.
    (sphere / "bend.ref.ply").unlink()
    one_line_error(main(["check", str(sphere / "bend.json")]), capfd, "does not exist")


def test_an_interrupted_report_leaves_everything_as_it_was(sphere, monkeypatch, capfd):
    report, xml, diffs = sphere / "report", sphere / "r.xml", sphere / "diffs"
    argv = ["check", str(sphere / "changed.json"), "--report", str(report), "--junit-xml",
            str(xml), "--diff-dir", str(diffs)]  # fmt: skip
    assert main(["check", str(sphere / "bend.json"), "--report", str(report)]) == 0
    old = {p.relative_to(report): p.read_bytes() for p in report.rglob("*") if p.is_file()}
    assert report_module.is_report(report)

    def interrupted(*args, **kwargs):  # after the images were copied into the new folder
        raise KeyboardInterrupt

    monkeypatch.setattr(report_module, "report_html", interrupted)
    assert main(argv) == 130
    new = {p.relative_to(report): p.read_bytes() for p in report.rglob("*") if p.is_file()}
    assert new == old  # the old report, whole
    assert not xml.exists() and not diffs.exists() or not list(diffs.iterdir())
    no_temporaries(sphere, report)
    monkeypatch.undo()
    capfd.readouterr()
    assert main(argv) == 1 and report_module.is_report(report)
    assert "changed" in (report / "index.html").read_text() and xml.is_file()


def test_a_report_folder_of_the_users_is_refused(sphere, capfd):
    folder = sphere / "mine"
    folder.mkdir()
    (folder / "notes.txt").write_text("mine")
    status = main(["check", str(sphere / "bend.json"), "--report", str(folder)])
    one_line_error(status, capfd, "it is a folder with other files")
    assert [p.name for p in folder.iterdir()] == ["notes.txt"]
    status = main(["check", str(sphere / "bend.json"), "--junit-xml", str(sphere / "r.txt")])
    one_line_error(status, capfd, "use one of the extensions .xml")
    no_temporaries(sphere)


# -- PNG baselines of every kind (issue 21) -----------------------------------------------------


def palette_image() -> np.ndarray:
    h, w = 30, 40
    y, x = np.mgrid[:h, :w]
    return np.dstack([(x * 6) % 256, (y * 8) % 256, np.full((h, w), 77)]).astype(np.uint8)


def test_every_colour_type_decodes_to_what_it_shows(tmp_path):
    rgb = palette_image()
    grey = rgb[:, :, 1]
    cases = {
        "rgb": (Image.fromarray(rgb, "RGB"), rgb),
        "grey": (Image.fromarray(grey, "L"), np.dstack([grey] * 3)),
        "grey16": (Image.fromarray(grey.astype(np.uint16) * 257), np.dstack([grey] * 3)),
        "palette": (Image.fromarray(rgb, "RGB").quantize(256, method=Image.Quantize.MEDIANCUT),
                    None),
    }  # fmt: skip
    alpha = np.full(grey.shape, 128, np.uint8)
    cases["grey_alpha"] = (Image.fromarray(np.dstack([grey, alpha]), "LA"),
                           np.round(grey * (128 / 255) + 255 * (127 / 255)))  # fmt: skip
    for name, (image, expected) in cases.items():
        path = tmp_path / f"{name}.png"
        image.save(path)
        info = read_png(path)
        pixels = read_rgb(path, info)
        assert pixels.shape == rgb.shape and pixels.dtype == np.uint8, name
        if name == "palette":  # looked up by hand: index -> palette entry
            indices = np.asarray(image)
            table = np.array(image.getpalette()[: 3 * 256], dtype=np.uint8).reshape(-1, 3)
            expected = table[indices]
            assert info.colour_type == 3
        if expected.ndim == 2:
            expected = np.dstack([expected] * 3)
        assert np.array_equal(pixels, expected.astype(np.uint8)), name
    # 16-bit RGB, written by hand (Pillow cannot): v * 257 decodes to v.
    path = tmp_path / "rgb16.png"
    path.write_bytes(png_bytes(rgb.astype(">u2") * 257, colour=2, depth=16))
    assert read_png(path).bit_depth == 16
    assert np.array_equal(read_rgb(path), rgb)


def png_bytes(samples: np.ndarray, colour: int, depth: int) -> bytes:
    """A PNG of (h, w, c) samples, filter 0 on every row."""
    h, w = samples.shape[:2]
    rows = samples.reshape(h, -1).astype(samples.dtype).tobytes()
    row = len(rows) // h
    raw = b"".join(b"\0" + rows[i * row:(i + 1) * row] for i in range(h))
    return PNG_SIGNATURE + chunk(b"IHDR", w.to_bytes(4, "big") + h.to_bytes(4, "big")
                                 + bytes([depth, colour, 0, 0, 0])) + \
        chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")  # fmt: skip


def chunk(kind: bytes, body: bytes) -> bytes:
    return len(body).to_bytes(4, "big") + kind + body + zlib.crc32(kind + body).to_bytes(4, "big")


@pytest.mark.parametrize("kind", ["grey", "grey_alpha", "rgb16", "rgba", "palette"])
def test_check_compares_every_colour_type_as_what_it_shows(sphere, kind, capfd):
    """A grey copy of a colour baseline must fail (it passed with error 0.0 before); exact
    copies in other encodings pass; a palette's figures are those of its decoded pixels."""
    rgb = read_rgb(sphere / "bend.png")
    path = sphere / f"{kind}.png"
    if kind == "grey":
        Image.fromarray(rgb).convert("L").save(path)
    elif kind == "grey_alpha":
        Image.fromarray(rgb).convert("LA").save(path)
    elif kind == "rgb16":
        path.write_bytes(png_bytes(rgb.astype(">u2") * 257, colour=2, depth=16))
    elif kind == "rgba":
        opaque = np.full(rgb.shape[:2], 255, np.uint8)
        Image.fromarray(np.dstack([rgb, opaque]), "RGBA").save(path)
    else:
        Image.fromarray(rgb).quantize(64).save(path)
    status = main(["check", str(sphere / "bend.json"), "--baseline", str(path), "--camera", "iso",
                   "--json"])  # fmt: skip
    result = CheckResult.from_json(capfd.readouterr().out.strip())
    if kind in ("grey", "grey_alpha"):
        assert status == 1 and result.changed > 10 * result.max_changed, result
    elif kind in ("rgb16", "rgba"):
        assert status == 0 and result.changed == 0.0
    else:
        expected = image_difference(rgb, np.asarray(Image.open(path).convert("RGB")), 16)
        assert result.changed == pytest.approx(expected.changed)


def zero_png(width: int, height: int) -> bytes:
    """A valid 1-bit greyscale PNG of ``width`` x ``height`` black pixels, made without
    compressing all of it: after a full flush deflate emits the same bytes for the same block,
    and the Adler-32 of n zero bytes is (n mod 65521) << 16 | 1."""
    total = height * (1 + (width + 7) // 8)
    block = 1 << 22
    count, rest = divmod(total, block)
    if count == 0:
        stream = zlib.compress(bytes(total), 9)
    else:
        deflate = zlib.compressobj(9)
        head = deflate.compress(bytes(block)) + deflate.flush(zlib.Z_FULL_FLUSH)
        body = deflate.compress(bytes(block)) + deflate.flush(zlib.Z_FULL_FLUSH)
        tail = deflate.compress(bytes(rest)) + deflate.flush(zlib.Z_FINISH)
        adler = ((total % 65521) << 16) | 1
        stream = head + body * (count - 1) + tail[:-4] + adler.to_bytes(4, "big")
    header = width.to_bytes(4, "big") + height.to_bytes(4, "big") + bytes([1, 0, 0, 0, 0])
    return PNG_SIGNATURE + chunk(b"IHDR", header) + chunk(b"IDAT", stream) + chunk(b"IEND", b"")


def test_the_zero_png_helper_makes_valid_files(tmp_path):
    path = tmp_path / "z.png"
    path.write_bytes(zero_png(5000, 3000))  # one deflate block: decoded here
    assert read_png(path).size == (5000, 3000)
    assert not read_rgb(path).any() and Image.open(path).size == (5000, 3000)
    path.write_bytes(zero_png(40000, 3000))  # four blocks, the repeated one and the checksum
    assert read_png(path, max_side=40_000).size == (40000, 3000)
    idat = path.read_bytes()[len(PNG_SIGNATURE) + 25 + 8 : -12 - 4]
    assert zlib.decompress(idat) == bytes(3000 * 5001)


@pytest.mark.parametrize("size", [(2**31, 1), (60000, 60000), (20000, 20000)])
def test_huge_baselines_are_refused_from_their_header(sphere, size, capfd):
    path = sphere / "huge.png"
    path.write_bytes(zero_png(*size))
    assert 40_000 < path.stat().st_size < 600_000  # what a hostile file of that kind weighs
    start = time.perf_counter()
    with pytest.raises(ImageError, match="baselines may be at most 10000 pixels"):
        read_png(path)
    assert time.perf_counter() - start < 1.0  # from the header: nothing is inflated
    status = main(["check", str(sphere / "bend.json"), "--baseline", str(path)])
    one_line_error(status, capfd, f"is {size[0]} x {size[1]} pixels")
    # In a batch it is that case's error row, never an abort.
    shutil.copyfile(path, sphere / "changed.png")
    done = edgedeform("check", "--batch", sphere, "--engine", "threads", "--jobs", "2")
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert re.search(r"changed\s+ERROR.*baselines may be at most", done.stdout), done.stdout


def test_compare_writes_its_json_and_figure_together_or_not_at_all(sphere, monkeypatch, capfd):
    from edgedeform.app.studies import comparison

    out_json, out_png = sphere / "q.json", sphere / "q.png"
    out_json.write_text("earlier results\n")
    argv = ["compare", str(sphere / "bend.json"), "--quick", "--arap-iterations", "5",
            "--json", str(out_json), "--figure", str(out_png)]  # fmt: skip
    real = comparison.write_figure

    def interrupted(*args, **kwargs):  # after the measurements, while the figure is drawn
        raise KeyboardInterrupt

    monkeypatch.setattr(comparison, "write_figure", interrupted)
    assert main(argv) == 130
    assert out_json.read_text() == "earlier results\n" and not out_png.exists()
    no_temporaries(sphere)
    monkeypatch.setattr(comparison, "write_figure", real)
    assert main(argv) == 0
    assert len(json.loads(out_json.read_text())["variants"]) == 9 and read_png(out_png).size
    assert capfd.readouterr().out.count("wrote ") == 2


def test_junit_xml_of_every_outcome_is_valid(tmp_path):
    """pass, fail (numbers in the message), error (control characters in it) against the
    schema, and read back by junitparser as CI systems read it."""
    import junitparser
    import xmlschema
    from edgedeform.app.checks.junit import junit_xml

    results = [
        CheckResult("a", "pass", changed=0.0, region=0.0, seconds=0.25),
        CheckResult("b & <c>", "fail", changed=0.5, region=0.25, max_distance=3e-3,
                    mean_distance=1e-3, handle_residual=2e-4, handles=3, seconds=1.0,
                    notes=["the session changed since the baseline was made"]),
        CheckResult("d", "error", message="crashed (signal 11)\x07 \x1b[0m", seconds=2.0),
    ]  # fmt: skip
    context = {"timestamp": "2026-01-02T03:04:05", "hostname": "ci", "command": "edgedeform …"}
    path = tmp_path / "r.xml"
    path.write_bytes(junit_xml(results, "cases", context))
    xmlschema.XMLSchema(str(SCHEMA)).validate(str(path))
    suite = next(iter(junitparser.JUnitXml.fromfile(str(path))))
    assert (suite.tests, suite.failures, suite.errors, suite.time) == (3, 1, 1, 3.25)
    cases = {case.name: case for case in suite}
    failure = cases["b & <c>"].result[0]
    assert isinstance(failure, junitparser.Failure)
    assert "0.5000 % of the pixels changed (at most 0.02 %)" in failure.message
    assert "max 0.003" in failure.message and "note: the session changed" in failure.text
    error = cases["d"].result[0]
    assert isinstance(error, junitparser.Error) and error.message.startswith("crashed (signal 11)")
    assert cases["a"].result == [] and cases["a"].classname == "cases"
    # The schema can fail: a testcase without its name is refused.
    broken = path.read_text().replace('name="a"', "", 1)
    with pytest.raises(xmlschema.XMLSchemaValidationError):
        xmlschema.XMLSchema(str(SCHEMA)).validate(broken)


@pytest.mark.slow
def test_sigterm_at_any_moment_leaves_a_whole_report_or_none(sphere):
    """A real process, SIGTERM at several moments of a check with --report and --junit-xml:
    afterwards the report is whole (the page and every picture it names) or absent, the XML
    likewise, and no temporary file or folder is left."""
    import signal

    from edgedeform.app.paths import REPO

    env = dict(os.environ, PYTHONPATH=str(REPO))
    report, xml = sphere / "report", sphere / "r.xml"
    command = [sys.executable, "-m", "edgedeform.app.cli", "check", str(sphere / "changed.json"),
               "--report", str(report), "--junit-xml", str(xml), "--diff-dir", str(sphere / "d")]
    # The moments are fractions of an uninterrupted run on this machine, so some land while it
    # works (after its imports, before its outputs) however fast or loaded the machine is.
    start = time.monotonic()
    whole = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    seconds = time.monotonic() - start
    assert whole.returncode == 1, whole.stderr  # the changed session fails its check
    outcomes = set()
    for fraction in (0.2, 0.45, 0.55, 0.65, 0.75, 0.9):
        shutil.rmtree(report, ignore_errors=True)
        shutil.rmtree(sphere / "d", ignore_errors=True)
        xml.unlink(missing_ok=True)
        process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)  # fmt: skip
        time.sleep(fraction * seconds)
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=120)
        # -15: before the CLI's handlers (still importing) or after them (the outputs are
        # committed, the interpreter is shutting down); 143: unwound. -11 was a signal inside
        # ``import vtk`` (test_a_signal_during_an_import_lands_after_it).
        assert process.returncode in (1, 143, -15), err
        assert "Traceback" not in err, err
        outcomes.add(process.returncode)
        if report.exists():
            page = (report / "index.html").read_text()
            named = re.findall(r'src="(images/[^"]+)"', page)
            assert len(named) == 3 and all((report / n).is_file() for n in named)
            assert xml.is_file() and b"</testsuites>" in xml.read_bytes()
        else:
            assert not xml.exists()
        no_temporaries(sphere)
    assert 143 in outcomes  # at least one signal landed while it worked
