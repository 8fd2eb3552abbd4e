"""The docs: ``mkdocs build --strict`` builds the site, its results tables come from the
benches' JSON, the API page lists exactly the served routes, and the README stays short."""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from manway.server.api.main import create_app
from tests.server.conftest import settings

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"


def _results_module():
    spec = importlib.util.spec_from_file_location("docs_results", ROOT / "tools" / "docs_results.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    run = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    return out


def _text(html: str) -> str:
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", html))


def test_every_page_builds_and_no_placeholder_is_left(site):
    pages = sorted(p.relative_to(site).as_posix() for p in site.rglob("*.html"))
    for page in ("index.html", "operator.html", "architecture.html", "api.html", "client.html", "site.html",
                 "results/passage.html", "results/perception.html", "results/evaluation.html"):
        assert page in pages
    for page in site.rglob("*.html"):
        assert "{{" not in page.read_text(), page
        assert not re.search(r"""(src|href)=["']https?://(?!127\.0\.0\.1|www\.mkdocs\.org)""", page.read_text()), page


def test_the_results_tables_carry_the_benches_numbers(site):
    bench = json.loads((DOCS / "passage_bench_seed3030.json").read_text())["methods"]
    passage = _text((site / "results" / "passage.html").read_text())
    for name, m in bench.items():  # each method's row, as the JSON has it
        assert f"{name} {m['targets']} {m['success_rate']:.2f}" in passage
    # the insert bench's verification: the returned path's verify alone; an older file's figure named for what it is
    ins = json.loads((DOCS / "insert_bench_seed74800.json").read_text())
    assert f"median of cells {ins['verification_ms_median_of_cells']:.1f} ms" in passage
    assert "verification [ms], median of cells" in passage
    assert "plan wall less planning [ms] (verification and more), median of cells" in passage
    # the insert bench scored where the task seats the dam: the seat's lock after ATTACH, its refusals beside
    seated = json.loads((DOCS / "insert_bench_seed78300.json").read_text())["rows"]
    n = sum(r["success"] for r in seated if r["geometry"] == "manway_0.40")
    refused = sum(r["attach_refused"] for r in seated if r["geometry"] == "manway_0.40")
    assert "seated within 3 mm / 1 deg (seat's lock, after ATTACH)" in passage
    assert f"manway_0.40 96 {n} ({100.0 * n / 96:.2f} %) 0 {refused} " in passage
    ev = json.loads((DOCS / "evaluation.json").read_text())
    evaluation = _text((site / "results" / "evaluation.html").read_text())
    assert f"this twin ({ev['trials']} trials)" in evaluation
    assert f"{ev['sim_task_s']['median']:.1f} s" in evaluation
    perception = _text((site / "results" / "perception.html").read_text())
    mean_mm = ev["absolute_errors"]["perception_translation_m"]["mean"] * 1000
    assert f"the {ev['trials']} campaign trials measured {mean_mm:.1f} mm mean" in perception


def test_a_placeholder_for_a_missing_number_fails_with_what_exists():
    r = _results_module()
    with pytest.raises(r.PlaceholderError, match="no 'succes_rate' under methods.passage_dagger"):
        r.render("{{ value passage_bench_seed3030.json methods.passage_dagger.succes_rate }}")
    with pytest.raises(r.PlaceholderError, match="one of"):
        r.render("{{ table nope evaluation.json }}")
    with pytest.raises(r.PlaceholderError, match="no results file 'gone.json'"):
        r.render("{{ value gone.json trials }}")
    assert r.render("{{ ratio evaluation.json trials sim_task_s.median .3f }} s") == \
        _ratio_text()


def test_the_api_page_lists_exactly_the_served_routes(tmp_path):
    served = {f"{m.upper()} {p}" for p, ops in create_app(settings(tmp_path)).openapi()["paths"].items() for m in ops}
    listed = re.findall(r"^\| `((?:GET|POST) /[^`]+)` \|", (DOCS / "api.md").read_text(), re.M)
    assert len(listed) == len(set(listed))
    assert set(listed) == served


def test_the_readme_is_short_and_states_the_two_commands():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 200
    assert "make run" in readme and "make test" in readme and "make docs" in readme


def _ratio_text() -> str:
    ev = json.loads((DOCS / "evaluation.json").read_text())
    return f"{ev['trials'] / ev['sim_task_s']['median']:.3f} s"


def test_every_label_the_readmes_first_run_names_is_on_the_page():
    """The README's operator quick start names the page's controls and texts in *italics*:
    each one (its literal parts around a station's name or an elision) is in the page's
    sources or the recovery offers it shows, so a renamed button fails here."""
    readme = (ROOT / "README.md").read_text()
    steps = readme.split("## The operator's first run", 1)[1].split("\n## ", 1)[0]
    sources = "\n".join(p.read_text() for p in sorted((ROOT / "static").glob("*.[hj][ts]*")))
    sources += (ROOT / "server" / "task" / "recovery.py").read_text()
    labels = re.findall(r"(?<![*\w])\*([^*\n]+)\*(?![*\w])", steps)
    assert len(labels) >= 20, labels
    missing = []
    for label in labels:
        parts = [p.strip(" —") for p in re.split(r"control room desk \d|desk \d|\((?:page|script)\)|\.\.\.|…", label)]
        missing += [(label, p) for p in parts if len(p) >= 3 and p not in sources]
    assert not missing, missing
