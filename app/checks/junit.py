"""JUnit XML for ``edgedeform check --junit-xml``: the result format CI systems read.

One ``<testsuites>`` holding one ``<testsuite>`` (named after the batch folder, or the session's
folder for a single check) with one ``<testcase>`` per session: ``classname`` the folder,
``name`` the case, ``time`` its seconds. A failed check has a ``<failure>`` whose message names
the figures out of tolerance and whose text holds every figure (image changes and limits, mesh
distances, handle residuals) and the baseline notes; a case that could not run (bad file, crash,
timeout) has an ``<error>``. The element and attribute names are those of Ant's JUnit formatter,
which Jenkins, GitLab and GitHub's test reporters read; ``tests/junit.xsd`` is the schema the
tests validate against.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence

_NOT_XML = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")


def _text(value: object) -> str:
    """Text XML 1.0 can hold (control characters other than tab and newline dropped)."""
    return _NOT_XML.sub("?", str(value))


def _seconds(value: float) -> str:
    return f"{max(float(value), 0.0):.3f}"


def junit_xml(results: Sequence, suite: str, context: dict[str, str]) -> bytes:
    """The JUnit XML document (UTF-8 bytes) of ``results`` (``CheckResult``s).

    ``context`` holds "timestamp" (ISO 8601, UTC), "hostname" and further properties (the
    command, versions) written as ``<property>`` elements.
    """
    counts = {status: sum(r.status == status for r in results) for status in ("fail", "error")}
    total = _seconds(sum(r.seconds for r in results))
    root = ET.Element("testsuites", {
        "name": "edgedeform check", "tests": str(len(results)),
        "failures": str(counts["fail"]), "errors": str(counts["error"]), "time": total,
    })  # fmt: skip
    attributes = {"name": _text(suite), "tests": str(len(results)),
                  "failures": str(counts["fail"]), "errors": str(counts["error"]),
                  "skipped": "0", "time": total}  # fmt: skip
    for key in ("timestamp", "hostname"):
        if context.get(key):
            attributes[key] = _text(context[key])
    testsuite = ET.SubElement(root, "testsuite", attributes)
    properties = ET.SubElement(testsuite, "properties")
    for key, value in context.items():
        if key not in ("timestamp", "hostname"):
            ET.SubElement(properties, "property", {"name": _text(key), "value": _text(value)})
    for result in results:
        case = ET.SubElement(testsuite, "testcase", {
            "classname": _text(suite), "name": _text(result.name),
            "time": _seconds(result.seconds),
        })  # fmt: skip
        details = result.figures() + [f"note: {note}" for note in result.notes]
        if result.status == "fail":
            failed = result.failure_lines()
            message = "; ".join(failed) or "out of tolerance"
            if result.updated:
                details.append("baseline updated: " + ", ".join(result.updated))
            element = ET.SubElement(case, "failure", {"message": _text(message),
                                                      "type": "RegressionFailure"})  # fmt: skip
            element.text = _text("\n".join(details + _files(result)))
        elif result.status == "error":
            element = ET.SubElement(case, "error", {"message": _text(result.message or "error"),
                                                    "type": "CheckError"})  # fmt: skip
            element.text = _text(result.message)
        if details:
            ET.SubElement(case, "system-out").text = _text("\n".join(details))
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"


def _files(result) -> list[str]:
    return [f"{role}: {path}" for role, path in (("actual", result.actual_image),
            ("diff", result.diff_image), ("baseline", result.baseline_image)) if path]  # fmt: skip
