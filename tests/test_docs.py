"""The documentation: its sources are complete and consistent, the benchmark pages come from the
results files, and the Sphinx site builds without a warning (``-W``), notebooks executed."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from conftest import load_script

import stochtp as st

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _pages_module():
    return load_script(DOCS / "make_benchmark_pages.py", "make_benchmark_pages")


def test_api_reference_lists_every_public_name():
    text = (DOCS / "api.md").read_text(encoding="utf-8")
    listed = set(re.findall(r"^   ([A-Za-z_][A-Za-z0-9_]*)$", text, flags=re.M))
    public = set(st.__all__) - {"__version__"}
    assert public <= listed, f"missing from docs/api.md: {sorted(public - listed)}"


def test_readme_is_short_and_its_links_resolve():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(readme.encode("utf-8")) <= 15_000
    # CI runs the README's test command (.ci/run): it must stay as written there
    assert 'pip install -e ".[test,dask]" && python3 -m pytest -q' in readme
    assert "python3 -m pytest -q" in (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", readme)
    local = [t for t in targets if not re.match(r"[a-z]+://", t)]
    assert local, "the README links to the documentation"
    for target in local:
        assert (ROOT / target).exists(), target


def test_docs_pages_link_to_existing_sources():
    for page in DOCS.rglob("*.md"):
        if "_build" in page.parts or "generated" in page.parts:
            continue
        for target in re.findall(r"\]\(([^)#\s]+\.(?:md|png|toml))(?:#[^)]*)?\)", page.read_text(encoding="utf-8")):
            if re.match(r"[a-z]+://", target) or target.startswith("generated/") or "/generated/" in target:
                continue
            assert (page.parent / target).exists(), f"{page.relative_to(ROOT)}: {target}"


def test_benchmark_pages_come_from_the_results_files(tmp_path):
    pages = _pages_module()
    results = tmp_path / "results"
    shutil.copytree(ROOT / "benchmarks" / "results", results)
    for name in ("long.csv", "long_fit.csv"):
        (results / name).unlink(missing_ok=True)
    (results / "states.csv").unlink()
    out = tmp_path / "pages"
    written = {p.stem: p.read_text(encoding="utf-8") for p in pages.write_pages(results, out)}
    assert set(written) == set(pages.PAGES)
    for name, text in written.items():
        assert "**Command:** `python benchmarks/" in text, name
        assert "2 cores" in text and "Xeon" in text, name
    # a missing results file gives a page that says so
    assert "have not been generated yet" in written["long"] and "bench_long.py" in written["long"]
    assert "have not been generated yet" in written["states"]
    # the tables hold the numbers of the files
    summary = pd.read_csv(results / "robust_summary.csv")
    row = summary.iloc[0]
    assert f"| {row['method']} | {row['problems']} | {row['right']} |" in written["robust"]
    assert (out / "solvers_time.png").is_file()
    startup = pd.read_csv(results / "startup.csv").set_index("case")
    assert f"| {startup.loc['import', 'what']} | {pages.seconds(startup.loc['import', 'seconds'])} |" \
        in written["startup"]

    # with long.csv present: one table per problem, the plot, the fit
    rows = [{"problem": prob, "N": N, "method": method, "rep": rep, "seconds": 1e-3 * N * (rep + 1),
             "outcome": "solved" if method != "moment" or prob == "a" else "SolveError:check_failed",
             "cost": float(N), "attempts": method, "cone_rows": 10 * N}
            for prob in ("a", "b") for N in (50, 100) for method in ("auto", "conic", "moment") for rep in range(3)]
    pd.DataFrame(rows).to_csv(results / "long.csv", index=False)
    pd.DataFrame([{"a": 1e-6, "p": 1.5, "points": 4}]).to_csv(results / "long_fit.csv", index=False)
    text = pages.long_page(results, pages.Plots(out))
    assert "## a" in text and "## b" in text and "(no solution)" in text
    assert "| 100 | 1000 | 200 ms | 200 ms |" in text  # N, cone rows, medians of 0.1, 0.2, 0.3 s
    assert (out / "long_time.png").is_file()


@pytest.mark.slow
def test_sphinx_build_is_clean(tmp_path):
    """``python -m sphinx -W --keep-going -b html docs OUT``: every page, the API reference, the
    notebooks executed, the benchmark pages generated."""
    for module in ("sphinx", "myst_nb", "numpydoc", "pydata_sphinx_theme"):
        pytest.importorskip(module)
    out = tmp_path / "html"
    env = {k: v for k, v in os.environ.items() if k != "STOCHTP_FAST"}  # the notebooks in full, as published
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                           "-d", str(tmp_path / "doctrees"), str(DOCS), str(out)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-5000:] + proc.stderr[-10000:]
    for page in ("index", "getting-started", "guide/methods", "guide/spec-files", "api", "api/stochtp.solve",
                 "guide/dissipativity", "api/stochtp.Dissipativity", "theory", "benchmarks/index",
                 "benchmarks/generated/robust", "reliability", "changelog"):
        assert (out / f"{page}.html").is_file(), page
    for notebook in sorted((ROOT / "notebooks").glob("*.ipynb")):
        html = (out / "notebooks" / f"{notebook.stem}.html").read_text(encoding="utf-8")
        assert "<img" in html, f"{notebook.stem}: no figure in the executed notebook"
    assert "st.InfeasibleError" in (out / "guide" / "methods.html").read_text(encoding="utf-8")
