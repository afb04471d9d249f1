"""Every success rate the docs quote as ``s/n = rate [low, high]`` is that count's Wilson interval.

The README, ``docs/`` and the grid descriptions quote about 150 rates by hand; a rate copied
from a three-decimal table and rounded again at two decimals (0.115 -> 0.12 for 0.1146) or a
count edited without its interval reads as a different result. Each number is checked at the
precision it is written with.
"""

from __future__ import annotations

import re
from pathlib import Path

from gap_rl.grid.stats import wilson_interval

ROOT = Path(__file__).resolve().parents[1]
NUMBER = r"(?:0|1)(?:\.\d+)?"
QUOTED_RATE = re.compile(rf"\b(\d+)/(\d+)\s+=\s+({NUMBER})\s+\[({NUMBER}),\s+({NUMBER})\]")  # may wrap a line


def _documents() -> list[Path]:
    files = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md")), *sorted((ROOT / "configs").rglob("*.yaml"))]
    return [f for f in files if f.is_file()]


def _as_written(value: float, written: str) -> str:
    decimals = len(written.split(".")[1]) if "." in written else 0
    return f"{value:.{decimals}f}"


def quoted_rate_errors(text: str, where: str) -> tuple[int, list[str]]:
    """How many ``s/n = rate [low, high]`` a text quotes, and those whose numbers are not the count's."""
    text = re.sub(r"(?m)^[ \t]*>[ \t]?", "", text)  # a blockquote's markers, so that a wrapped quote reads on
    matches = list(QUOTED_RATE.finditer(text))
    errors = []
    for m in matches:
        at = f"{where}:{text.count(chr(10), 0, m.start()) + 1}: {' '.join(m[0].split())!r}"
        s, n = int(m[1]), int(m[2])
        if n == 0 or s > n:
            errors.append(f"{at}: {s}/{n} is not a success count")
            continue
        low, high = wilson_interval(s, n)
        want = [_as_written(v, w) for v, w in zip((s / n, low, high), (m[3], m[4], m[5]))]
        if want != [m[3], m[4], m[5]]:
            errors.append(f"{at}, the count gives {want[0]} [{want[1]}, {want[2]}]")
    return len(matches), errors


def test_the_checker_catches_a_rounded_twice_interval_and_a_wrong_count():
    assert quoted_rate_errors("GAP 29/180 = 0.16 [0.11, 0.22] and 0.161 [0.115, 0.222]", "x")[1] == []
    assert quoted_rate_errors("29/180 = 0.161 [0.115, 0.222]", "x") == (1, [])
    found, errors = quoted_rate_errors("a\nGAP 29/180 = 0.16 [0.12, 0.22]; SS 9/300 = 0.04 [0.02, 0.06]", "f.md")
    assert found == 2 and len(errors) == 2
    assert errors[0].startswith("f.md:2:") and "0.16 [0.11, 0.22]" in errors[0]
    assert quoted_rate_errors("0/300 = 0.00 [0, 0.01] and 1/60 = 0.02 [0.003, 0.09]", "x") == (2, [])
    assert quoted_rate_errors("7/5 = 1.00 [0.5, 1.0]", "x")[1][0].endswith("is not a success count")
    wrapped = quoted_rate_errors("GAP stacked 29/180 = 0.16\n  [0.12, 0.22] and", "g.yaml")
    assert wrapped[0] == 1 and wrapped[1][0].startswith("g.yaml:1: '29/180 = 0.16 [0.12, 0.22]'")
    quoted = quoted_rate_errors("> a\n> against 29/180 = 0.16 [0.12,\n> 0.22], paired", "r.md")
    assert quoted[0] == 1 and quoted[1][0].startswith("r.md:2:")


def test_every_rate_the_docs_quote_matches_its_count():
    found, errors = 0, []
    for path in _documents():
        n, errs = quoted_rate_errors(path.read_text(encoding="utf-8"), str(path.relative_to(ROOT)))
        found, errors = found + n, errors + errs
    assert found >= 100, f"only {found} quoted rates found: has the docs' notation changed?"
    assert not errors, "quoted rates that are not their counts' Wilson intervals:\n" + "\n".join(errors)
