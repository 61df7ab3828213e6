"""``stochtp paper``: the whole study, as a user runs it (a subprocess), checked against
independent computations: a second solution method, closed forms, Riccati/Lyapunov,
and properties of the realisations (the dynamics they must obey)."""

import os
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.image
import numpy as np
import pandas as pd
import pytest
import scipy.integrate as si
import scipy.stats as ss
from conftest import closed_loop_covariance, lqr

import stochtp as st
from stochtp import paper

ROOT = Path(__file__).resolve().parents[1]
PAPER_FIGURES = ["fig01_motivating", "fig02_scalar_samples", "fig03_scalar_coefficients",
                 "fig04_scalar_stationary_pdf", "fig05_scalar_pdfs", "fig06_cstr_samples", "fig07_cstr_moments",
                 "fig08_cstr_pdfs", "fig09_cstr_fixed_noise", "fig10_cstr_variance_samples",
                 "fig11_cstr_variance_moments", "fig12_cstr_variance_pdfs"]
TURNPIKE_FIGURES = ["turnpike_distance", "turnpike_count"]
CFG = paper.config(fast=True)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "out"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-m", "stochtp", "paper", "--fast", "--out", str(out)],
                          capture_output=True, text=True, env=env, timeout=600, cwd=out.parent)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "stochtp paper" in proc.stderr  # the progress bar
    assert "written to" in proc.stdout
    return out


def frame(run_dir, name):
    return pd.read_parquet(run_dir / "frames" / f"{name}.parquet")


slow = pytest.mark.slow


@slow
def test_all_figures_written_as_png_and_pdf(run_dir):
    figs = run_dir / "figures"
    pngs = sorted(p.stem for p in figs.glob("*.png"))
    assert pngs == sorted(PAPER_FIGURES + TURNPIKE_FIGURES)
    assert sorted(p.stem for p in figs.glob("fig??_*.png")) == PAPER_FIGURES  # exactly Figs. 1-12
    for stem in pngs:
        image = matplotlib.image.imread(figs / f"{stem}.png")
        h, w = image.shape[:2]
        assert w in (700, 1400), (stem, w)  # half or full width of a two-column paper at 200 dpi
        assert 300 <= h <= 1400, (stem, h)
        assert image[..., :3].std() > 0.05, stem  # not blank
        pdf = (figs / f"{stem}.pdf").read_bytes()
        assert pdf.startswith(b"%PDF") and len(pdf) > 5000


@slow
def test_frames_as_parquet_and_csv(run_dir):
    names = {p.stem for p in (run_dir / "frames").glob("*.parquet")}
    assert names == {p.stem for p in (run_dir / "frames").glob("*.csv")}
    for fig in PAPER_FIGURES + TURNPIKE_FIGURES:
        assert any(n.startswith(fig + "_") for n in names), fig
    for name in names:
        pq = frame(run_dir, name)
        csv = pd.read_csv(run_dir / "frames" / f"{name}.csv")
        assert list(pq.columns) == list(csv.columns) and len(pq) == len(csv) > 0
        num = pq.select_dtypes("number").columns
        np.testing.assert_allclose(csv[num].to_numpy(float), pq[num].to_numpy(float), rtol=1e-12, atol=1e-15)


@slow
def test_motivating_trajectories_against_the_closed_form(run_dir):
    F = frame(run_dir, "fig01_motivating_trajectories")
    N = max(CFG.horizons["motivating"])
    # only x(N) <= 2 binds: u(k) = lam 2^(N-1-k), lam from x(N) = 2^N x0 + sum 2^(N-1-k) u(k) = 2
    lam = (2 - 2.0 ** N) / sum(4.0 ** j for j in range(N))
    u = lam * 2.0 ** (N - 1 - np.arange(N))
    x = np.array([2.0 ** k + sum(2.0 ** (k - 1 - j) * u[j] for j in range(k)) for k in range(N + 1)])
    assert np.all(np.abs(x) <= 2 + 1e-12) and x[-1] == pytest.approx(2.0)
    got = F[F["N"] == N].pivot(index="k", columns="variable", values="value")
    np.testing.assert_allclose(got["u"].dropna(), u, atol=1e-6)
    # a u error of 1e-9 (the solver's tolerance) grows like 2^k through x+ = 2x + u
    np.testing.assert_allclose(got["x"], x, atol=2.0 ** N * 1e-9)
    sol = st.solve(st.examples.motivating(), N, method="pce")  # a second method
    assert sol.cost == pytest.approx(float(np.sum(u ** 2)), rel=1e-8)
    np.testing.assert_allclose(got["u"].dropna(), sol.input_mean[:, 0], atol=1e-6)


@slow
def test_scalar_samples_obey_the_dynamics(run_dir):
    S = frame(run_dir, "fig02_scalar_samples_samples")
    N = max(CFG.horizons["scalar_noise"])
    g = S[S["N"] == N]
    x = g[g["variable"] == "x"].pivot(index="sample", columns="k", values="value").to_numpy()
    u = g[g["variable"] == "u"].pivot(index="sample", columns="k", values="value").to_numpy()
    assert x.shape == (16, N + 1) and u.shape == (16, N)
    w = x[:, 1:] - 2 * x[:, :-1] - u  # the realised noise: N(0, 0.5²), independent
    assert ss.kstest(w.ravel() / 0.5, "norm").pvalue > 1e-3
    assert np.all((x[:, 0] >= 0.6) & (x[:, 0] <= 1.4))


@slow
def test_scalar_coefficients_against_the_pce_method(run_dir):
    C = frame(run_dir, "fig03_scalar_coefficients_coefficients")
    N = max(CFG.horizons["scalar_noise"])
    sol = st.solve(st.examples.scalar_noise(), N, method="pce")
    src = sol.basis["source"].to_numpy()
    # Hermite noise germs: the monic and orthonormal coefficients coincide
    z_w = np.sqrt(np.sum(sol.X[:, 0, src == "w"] ** 2, axis=1))
    z_1 = sol.X[:, 0, src == "x0"][:, 0] / np.sqrt(1 / 12)
    got = C[(C["N"] == N) & (C["variable"] == "x")].pivot(index="k", columns="coefficient", values="value")
    # the frames come from the conic path ("auto"): both optima agree in cost to ~1e-11, but the
    # optimum is flat, so the coefficients only to about the square root of that (measured 1.6e-6)
    np.testing.assert_allclose(got["w"], z_w, atol=1e-5)
    np.testing.assert_allclose(got["1"], z_1, atol=1e-5)
    assert got.loc[0, "1"] == pytest.approx(0.8)


@slow
def test_stationary_histogram_and_densities_of_example_1(run_dir):
    S = frame(run_dir, "fig04_scalar_stationary_pdf_samples")
    assert len(S) == CFG.histogram_samples and set(S["k"]) == {CFG.stationary_step}
    n = len(S)
    # N(0, 1/3) in the middle (the turnpike); 5-sigma bounds of the sample mean and variance
    assert abs(S["value"].mean()) < 5 * np.sqrt(1 / 3 / n)
    assert abs(S["value"].var() - 1 / 3) < 5 * np.sqrt(2 / n) / 3
    P = frame(run_dir, "fig04_scalar_stationary_pdf_stationary_pdf")
    np.testing.assert_allclose(P["density"], ss.norm(0, np.sqrt(1 / 3)).pdf(P["x"]), rtol=1e-6, atol=1e-9)
    D = frame(run_dir, "fig05_scalar_pdfs_pdf")
    assert sorted(D["k"].unique()) == list(CFG.pdf_steps)
    for k, g in D.groupby("k"):
        assert si.trapezoid(g["density"], g["x"]) == pytest.approx(1.0, abs=2e-3), k
    d0 = D[D["k"] == 0]
    inside = d0[(d0["x"] > 0.65) & (d0["x"] < 1.35)]
    np.testing.assert_allclose(inside["density"], 1 / 0.8, rtol=1e-4)  # X0 ~ U[0.6, 1.4]


@slow
def test_example_1_densities_are_the_uniform_normal_convolution(run_dir):
    """X(k) = m + a·U[-1, 1] + N(0, s²): its density in closed form, from an independent PCE solve."""
    D = frame(run_dir, "fig05_scalar_pdfs_pdf")
    sol = st.solve(st.examples.scalar_noise(), CFG.pdf_horizon, method="pce")
    src = sol.basis["source"].to_numpy()
    for k, g in D.groupby("k"):
        m = sol.X[k, 0, 0]
        a = np.sqrt(3) * abs(sol.X[k, 0, src == "x0"][0])  # half-width of the uniform part
        s = np.sqrt(np.sum(sol.X[k, 0, src == "w"] ** 2))
        x = g["x"].to_numpy()
        if k == 0:
            ref = np.where(np.abs(x - m) < a, 1 / (2 * a), 0.0)
        elif a < 1e-6 * s:  # the uniform part has died out: Gaussian
            ref = ss.norm(m, s).pdf(x)
        else:
            ref = (ss.norm.cdf((x - m + a) / s) - ss.norm.cdf((x - m - a) / s)) / (2 * a)
        mask = np.abs(np.abs(x - m) - a) > 1e-3 if k == 0 else np.ones_like(x, bool)  # off the jumps
        np.testing.assert_allclose(g["density"].to_numpy()[mask], ref[mask], atol=1e-6 * ref.max(),
                                   err_msg=f"k = {k}")


@slow
def test_cstr_moments_equal_the_full_pce_solve_and_lyapunov(run_dir):
    M = frame(run_dir, "fig07_cstr_moments_moments")
    N = 30
    sol = st.solve(st.examples.cstr(), N, method="pce")
    got = M[M["N"] == N].set_index(["k", "variable"]).sort_index()
    ref = sol.moments.set_index(["k", "variable"]).sort_index()
    np.testing.assert_allclose(got["mean"], ref["mean"], atol=1e-6)
    np.testing.assert_allclose(got["variance"], ref["variance"], atol=1e-9)
    stat = frame(run_dir, "fig07_cstr_moments_stationary").set_index("variable")
    P = st.examples.cstr()
    W = np.eye(2) * 0.2 ** 2 / 12
    Sigma = closed_loop_covariance(P.A, P.B, np.zeros((1, 2)), W)  # no variance term: open loop
    np.testing.assert_allclose(stat.loc[["xA", "xB"], "variance"], np.diag(Sigma), rtol=1e-8)
    D = frame(run_dir, "fig08_cstr_pdfs_pdf")
    d0 = D[(D["k"] == 0) & (D["variable"] == "xA")]
    np.testing.assert_allclose(d0["density"], ss.norm(0.5, 0.05).pdf(d0["x"]), rtol=1e-5, atol=1e-8)


@slow
def test_fixed_noise_runs_share_one_noise_sequence(run_dir):
    F = frame(run_dir, "fig09_cstr_fixed_noise_trajectories")
    P = st.examples.cstr()
    assert sorted(F["N"].unique()) == list(CFG.fixed_noise_horizons)
    assert F["run"].nunique() == len(CFG.fixed_noise_horizons)  # one initial state per horizon
    noises = []
    for _, g in F.groupby(["N", "run"]):
        wide = g.pivot(index="k", columns="variable", values="value")
        x, u = wide[["xA", "xB"]].to_numpy(), wide["u"].to_numpy()[:-1, None]
        noises.append(x[1:] - x[:-1] @ P.A.T - u @ P.B.T)
    longest = max(noises, key=len)
    for w in noises:
        np.testing.assert_allclose(w, longest[: len(w)], atol=1e-10)
    assert np.all(np.abs(longest) <= 0.1)


@slow
def test_variance_penalised_stationary_pair_is_the_lqr(run_dir):
    stat = frame(run_dir, "fig11_cstr_variance_moments_stationary").set_index("variable")
    P = st.examples.cstr_variance()
    K, _ = lqr(P.A, P.B, np.diag([1e4, 0.0]), np.array([[0.1]]))
    Sigma = closed_loop_covariance(P.A, P.B, K, np.eye(2) * 0.2 ** 2 / 12)
    np.testing.assert_allclose(stat.loc[["xA", "xB"], "variance"], np.diag(Sigma), rtol=1e-6)
    assert stat.loc["u", "variance"] == pytest.approx((K @ Sigma @ K.T).item(), rel=1e-6)
    M = frame(run_dir, "fig11_cstr_variance_moments_moments")
    N = max(CFG.horizons["cstr_variance"])
    mid = M[(M["N"] == N) & (M["k"] == N // 2)].set_index("variable")
    # x_B's covariance converges like 0.88^(2k) (its open-loop mode): 1e-4 at k = 35
    np.testing.assert_allclose(mid.loc[["xA", "xB"], "variance"], np.diag(Sigma), rtol=0.88 ** N)


@slow
def test_turnpike_counts_bounded_and_report(run_dir):
    C = frame(run_dir, "turnpike_count_count")
    for name, g in C.groupby("example"):
        g = g.sort_values("N")
        counts = g["count"].to_numpy()
        assert counts[-1] <= counts[-2] + 1, (name, counts)  # bounded in N: a turnpike
        assert counts[-1] < 0.75 * g["N"].iloc[-1], (name, counts)
    report = (run_dir / "report.md").read_text()
    for title in ("Optimal costs per horizon", "Optimal stationary pairs", "Turnpike counts",
                  "Dissipativity certificate", "Chance-constraint audit"):
        assert f"## {title}" in report
    # the reported costs are those of an independent full-PCE solve
    table = _section_table(report, "### " + paper.TITLES["scalar_noise"])
    assert [int(r[0]) for r in table] == list(CFG.horizons["scalar_noise"])
    for row in table:
        cost = st.solve(st.examples.scalar_noise(), int(row[0]), method="pce").cost
        assert float(row[1]) == pytest.approx(cost, rel=1e-5), row
    stationary = report.split("## Optimal stationary pairs")[1]
    assert "Stage cost 0.75" in stationary  # Example 1's stationary E[U²] = 0.75


@slow
def test_dissipativity_certificate_against_closed_forms(run_dir):
    D = frame(run_dir, "report_dissipativity_certificate").set_index("example")
    assert list(D.index) == list(paper.EXAMPLES)
    eps = CFG.l2_eps
    assert (D["eps"] == eps).all()
    for name, row in D.iterrows():
        assert row["N"] == max(CFG.horizons[name]), name
    # Q = 0 and x+ = 2x + u (+ w): the unstable mode 2 is not seen by the cost, so no storage bounded
    # below makes the rotated cost strict (a turnpike all the same, through the state constraint)
    for name in ("motivating", "scalar_noise"):
        row = D.loc[name]
        assert not row["strict"] and row["applies"] and "λ = 2" in row["reason"], name
        assert np.isnan(row["alpha"]) and np.isnan(row["bound"]) and np.isnan(row["supply"]), name
    # the motivating example is deterministic with the turnpike (0, 0): the L² distance is |x(k)|
    N = int(D.loc["motivating", "N"])
    F = frame(run_dir, "fig01_motivating_trajectories")
    x = F[(F["N"] == N) & (F["variable"] == "x")].sort_values("k")["value"].to_numpy()
    assert D.loc["motivating", "count"] == int(np.sum(np.abs(x) > eps))
    # the CSTR: Q = 0 but A stable (R = 0.1 > 0): strict through a Lyapunov term, α below R
    P = st.examples.cstr()
    for name in ("cstr", "cstr_variance"):
        row = D.loc[name]
        assert row["strict"] and row["applies"] and row["reason"] == "", name
        assert 0 < row["alpha"] <= 0.1, name
        assert row["count"] <= row["bound"] == np.floor(row["supply"] / (row["alpha"] * eps ** 2)) + 1, name
    # without a variance term the optimal input is deterministic and the stationary gain is 0, so
    # δx(k) = (E X(k) - x̄) + A^k (X0 - E X0) - A^k (X^s(0) - x̄), the last two independent:
    # ‖δx(k)‖² = |E X(k) - x̄|² + tr A^k (Cov X0 + Σ) A^k', Σ the open-loop Lyapunov solution
    N = int(D.loc["cstr", "N"])
    M = frame(run_dir, "fig07_cstr_moments_moments")
    mean = M[(M["N"] == N)].pivot(index="k", columns="variable", values="mean")[["xA", "xB"]].to_numpy()
    xbar = frame(run_dir, "fig07_cstr_moments_stationary").set_index("variable").loc[["xA", "xB"], "mean"]
    Sigma = closed_loop_covariance(P.A, P.B, np.zeros((1, 2)), np.eye(2) * 0.2 ** 2 / 12)
    C0 = np.diag([0.05 ** 2, 0.08 ** 2]) + Sigma
    Ak = [np.linalg.matrix_power(P.A, k) for k in range(N + 1)]
    l2 = np.sqrt(np.sum((mean - xbar.to_numpy()) ** 2, axis=1) + [np.trace(A @ C0 @ A.T) for A in Ak])
    assert D.loc["cstr", "count"] == int(np.sum(l2 > eps))
    # the report lists the section
    report = (run_dir / "report.md").read_text()
    table = _section_table(report, "## Dissipativity certificate")
    assert [r[0] for r in table] == [paper.TITLES[n] for n in paper.EXAMPLES]
    assert [r[1] for r in table] == [str(bool(D.loc[n, "strict"])) for n in paper.EXAMPLES]
    assert table[2][-2:] == [str(int(D.loc["cstr", "count"])), str(int(D.loc["cstr", "bound"]))]


def test_dissipativity_frame_bad_input():
    sol = st.solve(st.examples.cstr(), 5)
    with pytest.raises(st.ProblemError, match="eps"):
        paper.dissipativity_frame({"cstr": sol}, eps=0.0)
    with pytest.raises(st.ProblemError, match="sources"):
        paper.dissipativity_frame([sol], eps=0.1)


def _section_table(text, heading):
    """The data rows of the first markdown table after ``heading``."""
    lines = text.split(heading, 1)[1].splitlines()
    rows = [ln for ln in lines if ln.startswith("|")]
    start = next(i for i, ln in enumerate(lines) if ln.startswith("|"))
    block = []
    for ln in lines[start:]:
        if not ln.startswith("|"):
            break
        block.append([c.strip() for c in ln.strip("|").split("|")])
    assert rows
    return block[2:]  # skip the header and the rule


def test_run_rejects_bad_arguments(tmp_path):
    a_file = tmp_path / "file.txt"
    a_file.write_text("not a directory")
    with pytest.raises(st.ProblemError, match="out: expected a directory"):
        paper.run(a_file, progress=False)
    with pytest.raises(st.ProblemError, match="cfg: expected a StudyConfig"):
        paper.run(tmp_path / "x", cfg={"fast": True}, progress=False)


def test_cli_bad_output_directory_exits_2(tmp_path):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-m", "stochtp", "paper", "--fast", "--out", str(a_file)],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 2
    assert "out: expected a directory" in proc.stderr


def test_figures_drawn_by_worker_processes(tmp_path):
    from concurrent.futures import ProcessPoolExecutor

    from stochtp import plotting

    counts = pd.DataFrame({"N": [10, 20, 30], "count": [5, 7, 7], "example": "cstr"})
    k = np.arange(21)
    distance = pd.DataFrame({"example": "cstr", "N": 20, "k": k, "distance": 0.5 ** np.minimum(k, 20 - k)})
    result = paper.PaperResult(tmp_path)
    with ProcessPoolExecutor(2) as pool:
        writer = paper._Writer(tmp_path, result, pool)
        writer.figure("count", plotting.turnpike_count, counts, hue="example")
        writer.figure("distance", paper.turnpike_distance_figure, distance, {"cstr": 0.01})
        writer.figure("bad", plotting.turnpike_count, counts, hue="gamma")
        with pytest.raises(st.ProblemError, match="hue"):  # a drawing error comes back from the worker
            writer.wait()
    for name in ("count", "distance"):
        image = matplotlib.image.imread(tmp_path / "figures" / f"{name}.png")
        assert image.shape[1] in (700, 1400) and image[..., :3].std() > 0.05
    with pytest.raises(st.ProblemError, match="workers"):
        paper.run(tmp_path / "w", workers=-1, progress=False)


def test_frame_builders_bad_input():
    sol = st.solve(st.examples.scalar_noise(), 6)
    samples = sol.sample(200, seed=1)
    with pytest.raises(st.ProblemError, match="no samples of 'y'"):
        paper.pdf_frame(sol, ["y"], [3], samples)
    with pytest.raises(st.ProblemError, match="points"):
        paper.pdf_frame(sol, ["x"], [3], samples, points=1)
    grid = st.sweep(st.examples.scalar_noise, [3], grid={"lower": [-2.0, -3.0]}, progress=False)
    with pytest.raises(st.ProblemError, match="grid"):
        paper.sample_frame(grid)
    with pytest.raises(st.ProblemError, match="measure"):
        paper.turnpike_frames(pd.DataFrame())
    # the density frame is the exact law: X(0) ~ U[0.6, 1.4]
    f = paper.pdf_frame(sol, ["x"], [0], samples)
    inside = f[(f["x"] > 0.61) & (f["x"] < 1.39)]
    np.testing.assert_allclose(inside["density"], 1.25, rtol=1e-6)
