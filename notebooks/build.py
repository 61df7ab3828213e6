"""Write the notebooks of this folder (without outputs): ``python notebooks/build.py``.

Each notebook follows one section of the paper; ``STOCHTP_FAST=1`` selects fewer and
shorter horizons (used by the test suite).
"""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent

SETUP = """\
%matplotlib inline
import os

import numpy as np
import pandas as pd
import stochtp as st
from stochtp import paper, plotting

FAST = os.environ.get("STOCHTP_FAST") == "1"   # the small version, for continuous integration"""

TURNPIKE = (
    "**What a turnpike is here.** For long horizons, the optimal solutions of a problem spend "
    "most of the horizon near one particular solution — the *turnpike* — and leave it only at "
    "the beginning (to get there from the initial state) and at the end (where the finite horizon "
    "makes it optimal to stop caring about the future). In a stochastic problem the turnpike is "
    "not a point but a *stationary distribution* of state and input: the optimal stationary pair "
    "of `st.stationary(problem)`.")

NOTEBOOKS: dict[str, list] = {}

NOTEBOOKS["01_motivating"] = [
    new_markdown_cell(
        "# 1. The motivating example: a deterministic turnpike\n\n"
        "Section 2 of *A Simulation Study on Turnpikes in Stochastic LQ Optimal Control* (Ou, Baumann, "
        "Grüne, Faulwasser) starts from the deterministic problem\n\n"
        "$$\\min_{u} \\sum_{k=0}^{N-1} u(k)^2 \\quad\\text{s.t.}\\quad x(k+1) = 2x(k) + u(k),\\ x(0) = 1,"
        "\\ x(k) \\in [-2, 2].$$\n\n" + TURNPIKE),
    new_code_cell(SETUP),
    new_markdown_cell(
        "stochtp treats a deterministic problem as a stochastic one whose random inputs are "
        "`st.Deterministic`; the state bound is a chance constraint on a deterministic state, i.e. a hard "
        "bound. We solve it for the paper's horizons $N = 3, 6, \\dots, 24$."),
    new_code_cell(
        "problem = st.examples.motivating()\n"
        "horizons = st.examples.PAPER_HORIZONS['motivating'][: 4 if FAST else None]\n"
        "sw = st.sweep(problem, horizons, progress=False)\n"
        "sw.summary[['N', 'cost', 'status', 'iterations']]"),
    new_markdown_cell(
        "Fig. 1 of the paper: every optimal trajectory first goes to the neighbourhood of $(x, u) = (0, 0)$, "
        "stays there, and leaves it at the end of the horizon, where the state runs up to the bound "
        "$x = 2$ because nothing is gained by keeping it small after $N$. The longer the horizon, the "
        "longer the stay near the turnpike $(0, 0)$; the excursions at the two ends keep the same length."),
    new_code_cell("plotting.horizon_trajectories(sw.moments)"),
    new_markdown_cell(
        "The optimal cost approaches 3: once at the turnpike the cost of staying there is zero, so the "
        "cost is that of the two excursions."),
    new_code_cell(
        "costs = sw.summary.set_index('N')['cost']\n"
        "costs"),
]

NOTEBOOKS["02_scalar_noise"] = [
    new_markdown_cell(
        "# 2. Scalar dynamics with noise (Example 1)\n\n"
        "$$X(k+1) = 2X(k) + U(k) + W(k),\\quad X_0 \\sim \\mathcal U[0.6, 1.4],\\quad W(k) \\sim "
        "\\mathcal N(0, 0.5^2),$$\n\n"
        "$$\\min \\sum_{k=0}^{N-1} \\mathbb E[U(k)^2] \\quad\\text{s.t.}\\quad "
        "\\mathbb P[-2 \\le X(k) \\le 2] \\ge 0.8,$$\n\n"
        "with the chance constraint tightened to $\\mathbb E[X] \\pm 3\\sqrt{\\mathbb V[X]} \\in [-2, 2]$. "
        "stochtp solves it by a causal polynomial chaos expansion: one Legendre germ for $X_0$ and one "
        "Hermite germ per noise step, and the coefficients of $X(k)$, $U(k)$ on the germ of $W(j)$, "
        "$j \\ge k$, are structurally zero (causality).\n\n" + TURNPIKE),
    new_code_cell(SETUP),
    new_code_cell(
        "problem = st.examples.scalar_noise()\n"
        "horizons = st.examples.PAPER_HORIZONS['scalar_noise'][: 4 if FAST else None]\n"
        "sw = st.sweep(problem, horizons, progress=False)\n"
        "sw.summary[['N', 'cost', 'status']]"),
    new_markdown_cell(
        "**Realisations (Fig. 2).** Sixteen sample trajectories per horizon: noisy, no turnpike in sight."),
    new_code_cell("plotting.sample_trajectories(paper.sample_frame(sw, n=16, seed=1))"),
    new_markdown_cell(
        "**PCE coefficients (Fig. 3).** In the paper's monic basis, $x_0$ is the mean, $x_1$ the coefficient "
        "of $\\phi_1 = \\xi - 0.5$ (the initial uncertainty) and "
        "$x^w_\\Sigma(k) = \\sqrt{\\sum_i x_i^w(k)^2}$ aggregates all noise germs. The mean and the "
        "initial uncertainty are driven to zero, the noise part settles at $\\sqrt{1/3}$: the coefficients "
        "have a turnpike."),
    new_code_cell("plotting.coefficient_trajectories(paper.aggregated_coefficients(sw))"),
    new_markdown_cell(
        "**The optimal stationary pair.** Among all stationary distributions of $X^+ = 2X + U + W$ the "
        "cheapest is $X \\sim \\mathcal N(0, 1/3)$ with $U = -1.5X$ (cost $\\mathbb E[U^2] = 0.75$); the "
        "chance constraint is inactive there ($3\\sqrt{1/3} < 2$)."),
    new_code_cell(
        "stat = st.stationary(problem)\n"
        "stat.moments"),
    new_markdown_cell(
        "**Distributions (Figs. 4 and 5).** For $N = 50$ (shorter in the fast version) the histogram of "
        "$10^4$ samples at mid-horizon matches the stationary PDF, and the exact PDFs of $X(k)$ stay on it "
        "throughout the middle of the horizon."),
    new_code_cell(
        "N = 20 if FAST else 50\n"
        "sol = st.solve(problem, N)\n"
        "samples = sol.sample(2_000 if FAST else 10_000, seed=2)\n"
        "x = np.linspace(-3, 3, 301)\n"
        "stationary_pdf = pd.DataFrame({'variable': 'x', 'x': x, 'density': stat.pdf('x', x)})\n"
        "plotting.pdf_histogram(samples, stationary_pdf, 'x', k=N // 2).figure   # an Axes: show its figure"),
    new_code_cell(
        "steps = list(range(0, N + 1, 10 if not FAST else 5))\n"
        "pdfs = paper.pdf_frame(sol, ['x'], steps, samples)\n"
        "plotting.pdf_ridges(samples, pdfs, ['x'], stationary=stationary_pdf, title=f'$N = {N}$')"),
    new_markdown_cell(
        "**Measuring the turnpike.** The distance of the moments to the stationary pair is small in the "
        "middle of every horizon, and the number of steps with a distance above $\\varepsilon$ does not "
        "grow with $N$."),
    new_code_cell(
        "tp = st.turnpike(sw, stat, eps=1e-2, metric='moments')\n"
        "distance, count = paper.turnpike_frames(tp)\n"
        "plotting.turnpike_distance(distance, eps=1e-2).figure"),
    new_code_cell("count"),
]

NOTEBOOKS["03_cstr"] = [
    new_markdown_cell(
        "# 3. A linearised chemical reactor (Example 2)\n\n"
        "Two states (concentrations $x_A$, $x_B$), one input, independent uniform noise on $[-0.1, 0.1]$ "
        "per state, a Gaussian initial state, and the economic stage cost "
        "$\\ell = \\mathbb E[x_A + 0.1u^2 + 24x_B - 0.5u]$. No variance term and a stable $A$: the "
        "optimal input is deterministic, the state covariance converges to the open-loop Lyapunov "
        "solution.\n\n" + TURNPIKE),
    new_code_cell(SETUP),
    new_code_cell(
        "problem = st.examples.cstr()\n"
        "horizons = (10, 20, 40) if FAST else st.examples.PAPER_HORIZONS['cstr']\n"
        "sw = st.sweep(problem, horizons, progress=False)\n"
        "sw.summary[['N', 'cost', 'status', 'solve_s']]"),
    new_markdown_cell("**Realisations (Fig. 6).** Sixteen per horizon; the input has no spread."),
    new_code_cell("plotting.sample_trajectories(paper.sample_frame(sw, n=16, seed=1))"),
    new_markdown_cell(
        "**Moments (Fig. 7)** against those of the optimal stationary pair (dashed): the deterministic "
        "steady state and the Lyapunov covariance."),
    new_code_cell(
        "stat = st.stationary(problem)\n"
        "plotting.moment_trajectories(sw.moments, stationary=stat.moments)"),
    new_markdown_cell("**Distributions (Fig. 8)**: exact PDFs of $x_A(k)$, $x_B(k)$ against histograms."),
    new_code_cell(
        "N = 40 if FAST else 50\n"
        "sol = sw[N]\n"
        "samples = sol.sample(2_000 if FAST else 10_000, seed=2)\n"
        "steps = list(range(0, N + 1, 10))\n"
        "pdfs = paper.pdf_frame(sol, ['xA', 'xB'], steps, samples)\n"
        "plotting.pdf_ridges(samples, pdfs, ['xA', 'xB'], title=f'$N = {N}$')"),
    new_markdown_cell(
        "**One noise realisation (Fig. 9).** Fix one noise sequence, pick several initial states and "
        "horizons, and simulate the real system under each optimal causal policy: the trajectories merge "
        "into one noise-driven path — the turnpike seen pathwise."),
    new_code_cell(
        "fixed_horizons = (20, 40) if FAST else (20, 40, 60, 80)\n"
        "fixed = st.fixed_noise_experiment(problem, fixed_horizons, len(fixed_horizons), seed=3, pairing='zip')\n"
        "plotting.fixed_noise(fixed)"),
]

NOTEBOOKS["04_variance_penalisation"] = [
    new_markdown_cell(
        "# 4. Variance penalisation (Example 3)\n\n"
        "The CSTR of Example 2 with $\\gamma\\,\\mathbb V[x_A]$ added to the stage cost. The penalty "
        "changes the turnpike — the stationary pair now has a feedback gain, a narrower $x_A$ and a wider "
        "$x_B$ and $u$ — but does not destroy it.\n\n" + TURNPIKE),
    new_code_cell(SETUP),
    new_code_cell(
        "gammas = (0.0, 1e4) if FAST else (0.0, 1e2, 1e4)\n"
        "stationary = {g: st.stationary(st.examples.cstr_variance(g)) for g in gammas}\n"
        "pd.concat([s.moments.assign(gamma=g) for g, s in stationary.items()]).pivot(\n"
        "    index='variable', columns='gamma', values='variance')"),
    new_markdown_cell("The paper's $\\gamma = 10^4$ over its horizons: moments (Fig. 11) and realisations (Fig. 10)."),
    new_code_cell(
        "problem = st.examples.cstr_variance(1e4)\n"
        "horizons = (10, 40, 60) if FAST else st.examples.PAPER_HORIZONS['cstr_variance']\n"
        "sw = st.sweep(problem, horizons, progress=False)\n"
        "plotting.moment_trajectories(sw.moments, stationary=stationary[1e4].moments)"),
    new_code_cell("plotting.sample_trajectories(paper.sample_frame(sw, n=16, seed=1))"),
    new_markdown_cell(
        "The turnpike measure with and without the penalty ($\\varepsilon = 0.05$; the reactor's slow mode, "
        "eigenvalue 0.88, makes its turnpike shallow): both counts stop growing with $N$."),
    new_code_cell(
        "counts = []\n"
        "for g in (0.0, 1e4):\n"
        "    p = st.examples.cstr_variance(g)\n"
        "    tp = st.turnpike(st.sweep(p, horizons, progress=False), stationary[g], eps=5e-2, metric='moments')\n"
        "    counts.append(paper.turnpike_frames(tp)[1].assign(gamma=f'γ = {g:g}'))\n"
        "plotting.turnpike_count(pd.concat(counts), hue='gamma').figure"),
]

NOTEBOOKS["05_your_own_problem"] = [
    new_markdown_cell(
        "# 5. Your own problem\n\n"
        "A template: a lightly damped oscillator with a Beta-distributed initial state, Gaussian noise, "
        "a quadratic cost and a chance constraint on the input. Change anything — the matrices, the "
        "distributions (`st.Normal`, `st.Uniform`, `st.Beta`, `st.Gamma`, `st.Deterministic`, "
        "`st.MultivariateNormal`, `st.Chaos`), the costs, the constraints — and rerun.\n\n" + TURNPIKE),
    new_code_cell(SETUP),
    new_code_cell(
        "dt = 0.1\n"
        "problem = st.StochasticLQ(\n"
        "    [[1.0, dt], [-dt, 0.98]], [[0.0], [dt]],\n"
        "    x0=[st.Beta(2.0, 3.0, low=0.5, high=1.5), st.Normal(0.0, 0.1)],\n"
        "    w=[st.Normal(0.0, 0.01), st.Normal(0.0, 0.02)],\n"
        "    Q=[[1.0, 0.0], [0.0, 0.1]], R=[[0.5]], q=[-0.4, 0.0],\n"
        "    chance=[st.Chance(input='u', lower=-1.0, upper=1.0, prob=0.9)],\n"
        "    state_names=['p', 'v'], input_names=['u'])\n"
        "horizons = (10, 20) if FAST else (10, 20, 40, 60)\n"
        "sw = st.sweep(problem, horizons, progress=False)\n"
        "sw.summary[['N', 'cost', 'status']]"),
    new_code_cell(
        "stat = st.stationary(problem)\n"
        "print('active constraints:', stat.active)\n"
        "plotting.moment_trajectories(sw.moments, stationary=stat.moments)"),
    new_code_cell("plotting.sample_trajectories(paper.sample_frame(sw, n=16, seed=0))"),
    new_code_cell(
        "tp = st.turnpike(sw, stat, eps=1e-3, metric='moments')\n"
        "distance, count = paper.turnpike_frames(tp)\n"
        "plotting.turnpike_distance(distance, eps=1e-3).figure"),
    new_markdown_cell(
        "Every frame is a tidy pandas frame: save it with `frame.to_parquet(...)`, or run a batch of "
        "horizons and parameters from a TOML file with `stochtp sweep SPEC.toml --out DIR`."),
]


def build(directory: Path = HERE) -> list[Path]:
    """Write every notebook (no outputs) and return their paths."""
    paths = []
    for name, cells in NOTEBOOKS.items():
        nb = new_notebook(cells=cells, metadata={
            "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"},
            "language_info": {"name": "python"}})
        path = directory / f"{name}.ipynb"
        nbformat.validate(nb)
        nbformat.write(nb, path)
        paths.append(path)
    return paths


if __name__ == "__main__":
    for p in build():
        print(p.name)
