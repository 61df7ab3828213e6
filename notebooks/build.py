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


NOTEBOOKS["07_dissipativity"] = [
    new_markdown_cell(
        "# 7. Dissipativity: a certificate for the turnpike\n\n"
        "The other notebooks *measure* the turnpike. Strict dissipativity *proves* it: a storage "
        "function $\\lambda(k, X)$, bounded below, for which the rotated stage cost\n\n"
        "$$\\ell(X(k), U(k)) - \\ell^s + \\lambda(k, X(k)) - \\lambda(k+1, X(k+1)) "
        "\\ge \\alpha\\,\\|\\delta z(k)\\|_{L^2}^2$$\n\n"
        "along every causal input, where $\\delta z(k) = (X(k), U(k)) - (X^s(k), U^s(k))$ is the "
        "deviation from the optimal stationary process driven by **the same noise**. Summed over the "
        "horizon, the rotated costs are the optimal cost less $N\\ell^s$ plus two storage terms, which "
        "converge with $N$: so the number of steps with $\\|\\delta z(k)\\|_{L^2} > \\varepsilon$ "
        "has a bound that does not grow with $N$ (see the user guide page *Dissipativity*).\n\n"
        + TURNPIKE),
    new_code_cell(SETUP),
    new_markdown_cell(
        "**The verdicts.** `st.dissipativity(problem)` builds the storage at the optimal stationary pair "
        "and says whether it is strict (`alpha` $> 0$) and whether the certificate is one for the "
        "stationary pair (`applies`: no chance constraint binds there). The CSTR is strict although its "
        "cost does not see the state ($Q = 0$): its $A$ is stable, and a Lyapunov term in the storage makes "
        "the rotated cost strict. Example 1 and the motivating example are not: the unstable mode "
        "$x^+ = 2x$ is invisible to the cost $\\mathbb E[u^2]$ (their turnpike comes from the state "
        "constraint, which this certificate does not use)."),
    new_code_cell(
        "verdicts = {name: st.dissipativity(make()) for name, make in paper.EXAMPLES.items()}\n"
        "pd.DataFrame([{'example': name, 'strict': d.strict, 'alpha': d.alpha, 'applies': d.applies}\n"
        "              for name, d in verdicts.items()])"),
    new_code_cell("print(verdicts['scalar_noise'].reason)"),
    new_markdown_cell(
        "**Rotated cost and storage over $k$** for the CSTR. The plain storage "
        "$\\lambda(k, X) = -\\mu'(\\mathbb E X - \\bar x) - 2\\,\\mathbb E[(X - X^s(k))' P (X^s(k) - \\bar x)]$ "
        "makes the rotated cost the quadratic form $\\mathbb E[\\delta z]' H\\, \\mathbb E[\\delta z] + "
        "\\mathbb E[\\widetilde{\\delta z}' \\tilde W \\widetilde{\\delta z}]$ exactly; with $Q = 0$ "
        "that form only sees the input, and the rotated cost is near zero while the state converges. "
        "The storage augmented by $\\mathbb E[\\delta x]' Y_m \\mathbb E[\\delta x] + "
        "\\mathbb E[\\widetilde{\\delta x}' Y_f \\widetilde{\\delta x}]$ gives the dashed rotated cost, "
        "which stays above $\\alpha\\|\\delta z(k)\\|^2_{L^2}$ (dotted)."),
    new_code_cell(
        "from matplotlib.figure import Figure\n\n"
        "problem = st.examples.cstr()\n"
        "d = verdicts['cstr']\n"
        "N = 40 if FAST else 80\n"
        "sol = st.solve(problem, N)\n"
        "fig = Figure(figsize=(7.0, 2.6), layout='constrained')\n"
        "left, right = fig.subplots(1, 2)\n"
        "plotting.dissipation(d, sol, ax=left)\n"
        "plotting.dissipation(d, sol, ax=right)   # the same, near zero: the rotated costs\n"
        "right.set_ylim(-0.005, 1.2 * d.rotated(sol)['augmented'].max())\n"
        "right.set_ylabel('')\n"
        "fig"),
    new_markdown_cell(
        "The identity behind it, checked on this solution: the rotated costs sum to "
        "$J_N - N\\ell^s + \\lambda(0, X(0)) - \\lambda(N, X(N))$, with $J_N$ the cost without its "
        "terminal term."),
    new_code_cell(
        "storage, rotated = d.storage(sol)['storage'], d.rotated(sol)\n"
        "J = sol.stage_costs[:-1].sum()\n"
        "total = J - N * d.stationary.stage_cost + storage.iloc[0] - storage.iloc[-1]\n"
        "print(f'sum of the rotated costs {rotated[\"rotated\"].sum():.10g}, identity {total:.10g}')\n"
        "print(f'augmented rotated cost >= alpha |dz|^2 at every k: '\n"
        "      f'{bool((rotated[\"augmented\"] >= rotated[\"lower\"] - 1e-12).all())}')"),
    new_markdown_cell(
        "**The pathwise $L^2$ turnpike.** The distance $\\|(X, U)(k) - (X^s, U^s)(k)\\|_{L^2}$ is exact "
        "from the PCE coefficients (`st.l2_distance`); `st.turnpike(..., metric='l2')` measures it over a "
        "sweep and fits $C\\,(q^k + q^{N-k})$. The deviation obeys the dynamics without noise, so its "
        "fluctuation decays like $(A - BK)^k$: the fitted $q$ is the spectral radius of the stationary "
        "closed loop (0.88 for the CSTR, whose stationary gain is 0). Dashed: the "
        "slope $q^k$, dotted: $\\rho^k$, both through the longest horizon's distance at $k = N/2$; the "
        "distance takes that slope once the faster mode of $A$ (0.76) has died out."),
    new_code_cell(
        "horizons = (10, 20, 40) if FAST else (10, 20, 40, 60, 80)\n"
        "sw = st.sweep(problem, horizons, progress=False)\n"
        "eps = 0.05\n"
        "tp = st.turnpike(sw, d.stationary, eps=eps, metric='l2')\n"
        "rho = max(abs(np.linalg.eigvals(d.stationary.closed_loop)))\n"
        "print(f'fitted rate q = {tp.rate.q:.4f}, spectral radius of A - BK = {rho:.4f}')\n"
        "ax = plotting.turnpike_distance(tp.distances, eps=eps, ylabel='$L^2$ distance to $(X^s, U^s)$')\n"
        "longest, mid = max(horizons), max(horizons) // 2\n"
        "at_mid = tp.distances.query('N == @longest and k == @mid')['distance'].iloc[0]\n"
        "k = np.arange(mid + 1)\n"
        "for q, ls, label in ((tp.rate.q, '--', f'$q = {tp.rate.q:.3f}$'), (rho, ':', rf'$\\rho = {rho:.2f}$')):\n"
        "    ax.plot(k, at_mid * q ** (k - mid), color='black', ls=ls, lw=0.8, label=label)\n"
        "ax.legend(ncol=3, loc='upper center', bbox_to_anchor=(0.5, -0.22), fontsize=6)\n"
        "ax.figure"),
    new_markdown_cell(
        "**The certified bound against the measured count.** For every horizon, the number of states "
        "$k \\in \\{0, \\dots, N\\}$ with $\\|X(k) - X^s(k)\\|_{L^2} > \\varepsilon$, and "
        "`d.bound(sol, eps)` $= \\lfloor (J_N - N\\ell^s + \\lambda_Y(0) - \\lambda_Y(N)) / "
        "(\\alpha\\varepsilon^2) \\rfloor + 1$. Both stop growing with $N$. The bound is conservative "
        "— $\\alpha$ is small when the cost sees the state only through the input ($\\alpha < R = 0.1$ "
        "here) — but it is a proof, where the count is a measurement."),
    new_code_cell(
        "rows = []\n"
        "for N_, s in sw.solutions.items():\n"
        "    count = int((d.distance(s)['state_l2'] > eps).sum())\n"
        "    rows += [{'N': N_, 'count': count, 'series': 'measured'},\n"
        "             {'N': N_, 'count': d.bound(s, eps), 'series': 'certified bound'}]\n"
        "counts = pd.DataFrame(rows)\n"
        "ax = plotting.turnpike_count(counts, hue='series')\n"
        "ax.set_yscale('log')\n"
        "ax.set_ylim(1, 3 * counts['count'].max())\n"
        "ax.figure"),
    new_code_cell("counts.pivot(index='N', columns='series', values='count')"),
    new_markdown_cell(
        "Chebyshev's inequality turns the distances into probabilities: "
        "$\\mathbb P[|X(k) - X^s(k)| \\ge \\varepsilon] \\le \\|X(k) - X^s(k)\\|^2_{L^2} / \\varepsilon^2$, "
        "the probability that a realisation of the optimum is farther than $\\varepsilon$ from the "
        "stationary process under the same noise."),
    new_code_cell(
        "pb = d.probability_bound(sol, 0.1)\n"
        "pb[pb['k'] % 10 == 0]"),
    new_markdown_cell(
        "**Where there is no certificate.** Example 1 without its chance constraint has no turnpike: "
        "$u \\equiv 0$ is optimal, the rotated cost $\\mathbb E[\\delta u^2]$ stays at $0.75$ per step "
        "while the $L^2$ distance doubles at every step, and `bound` raises. With the bounds "
        "$\\pm 1.7$ the chance constraint binds at the stationary optimum, and the certificate does not "
        "apply to the constrained pair."),
    new_code_cell(
        "free = st.examples.scalar_noise().replace(chance=())\n"
        "d_free = st.dissipativity(free)\n"
        "s = st.solve(free, 12)\n"
        "print('rotated cost per step:', d_free.rotated(s)['rotated'].round(6).unique())\n"
        "print('L2 distance ratio at the end:', d_free.distance(s)['state_l2'].pct_change().iloc[-1] + 1)\n"
        "try:\n"
        "    d_free.bound(s, 0.1)\n"
        "except st.ProblemError as exc:\n"
        "    print('ProblemError:', str(exc)[:90], '...')\n"
        "print('bounds ±1.7, applies:', st.dissipativity(st.examples.scalar_noise(-1.7, 1.7)).applies)"),
]

NOTEBOOKS["08_nonlinear"] = [
    new_markdown_cell(
        "# 8. Nonlinear dynamics: the Van de Vusse reactor by Galerkin PCE\n\n"
        "`st.PolynomialOCP` takes polynomial dynamics $x^+ = f(x, u, w, \\theta)$ as a Python function of "
        "CasADi symbols and solves the stochastic OCP by Galerkin projection on a causal chaos basis "
        "(total degree $d$, memory $K$: only the germs of the last $K$ noise steps). The isothermal "
        "Van de Vusse reactor,\n\n"
        "$$\\dot x_1 = -k_1 x_1 - k_3 x_1^2 + (1 - x_1)u, \\qquad \\dot x_2 = k_1 x_1 - k_2 x_2 - x_2 u,"
        "\\qquad k = (50, 100, 100),$$\n\n"
        "discretised by explicit Euler ($h = 0.002$, which keeps it polynomial), tracks its steady state "
        "$(0.25, 0.1)$ at $u = 25$ from a random initial state, with additive noise on $x_1$ and the chance "
        "constraint $P[x_2 \\ge 0.06] \\ge 0.9$.\n\n" + TURNPIKE + " Polynomial dynamics have no "
        "stationary pair computed here, so the reference of the moment distances is the middle of the "
        "longest horizon."),
    new_code_cell(SETUP + """
import casadi as ca
import matplotlib.pyplot as plt

H, K1, K2, K3 = 0.002, 50.0, 100.0, 100.0


def reactor(degree=2, memory=3):
    def f(x, u, w, th):
        x1, x2 = x[0], x[1]
        return [x1 + H * (-K1 * x1 - K3 * x1 ** 2 + (1 - x1) * u[0]) + w[0],
                x2 + H * (K1 * x1 - K2 * x2 - x2 * u[0])]

    return st.PolynomialOCP(
        f, x0=[st.Normal(0.4, 0.02), st.Normal(0.1, 0.005)], w=[st.Normal(0.0, 0.002)],
        stage_cost=lambda x, u: (x[0] - 0.25) ** 2 + (x[1] - 0.1) ** 2 + 1e-4 * (u[0] - 25.0) ** 2,
        terminal_cost=lambda x: (x[0] - 0.25) ** 2 + (x[1] - 0.1) ** 2,
        chance=st.Chance(state="x2", lower=0.06, prob=0.9), degree=degree, memory=memory,
        state_names=["x1", "x2"], input_names=["u"])


N = 10 if FAST else 30
problem = reactor()
problem"""),
    new_markdown_cell(
        "## The moments\n\n`st.solve` builds one NLP over the chaos coefficients and solves it with IPOPT. "
        "`sol.moments` holds the PCE means and variances; `sol.truncation` what the projection dropped "
        "at each step (the degree and memory caps)."),
    new_code_cell(
        "sol = st.solve(problem, N)\n"
        "print(sol, f\"build {sol.stats['build_s']:.2f} s, solve {sol.stats['solve_s']:.2f} s\")\n"
        "print('largest truncation per step:', float(sol.truncation.max()))\n"
        "sol.moments.pivot_table(index='k', columns='variable', values=['mean', 'variance']).head()"),
    new_markdown_cell(
        "## PCE against Monte Carlo of the true system\n\n"
        "`sol.simulate(runs, seed)` draws the germs, evaluates the input chaos at the realised germs "
        "(the causal policy) and simulates the true $f$, without projection. The bands are two standard "
        "errors of the Monte Carlo mean."),
    new_code_cell(
        "runs = 2000 if FAST else 10_000\n"
        "mc = sol.simulate(runs, seed=1)\n"
        "both = sol.moments.merge(mc, on=['k', 'variable'], suffixes=('_pce', '_mc'))\n"
        "both['z_mean'] = (both['mean_pce'] - both['mean_mc']) / np.sqrt(both['variance_mc'] / runs)\n"
        "fig, axes = plt.subplots(1, 3, figsize=(12, 3))\n"
        "for ax, var in zip(axes, ['x1', 'x2', 'u'], strict=True):\n"
        "    g = both[both['variable'] == var]\n"
        "    se = 2 * np.sqrt(g['variance_mc'] / runs)\n"
        "    ax.fill_between(g['k'], g['mean_mc'] - se, g['mean_mc'] + se, alpha=0.3, label='Monte Carlo ± 2 se')\n"
        "    ax.plot(g['k'], g['mean_pce'], 'k.', label='PCE')\n"
        "    ax.set_title(f'mean of {var}')\n"
        "axes[0].legend()\n"
        "both.groupby('variable')['z_mean'].agg(lambda z: float(np.abs(z).max()))"),
    new_markdown_cell(
        "The chance constraint on the true system: the fraction of runs with $x_2 < 0.06$ at each step "
        "against the allowed risk $0.1$ (Cantelli's tightening is conservative)."),
    new_code_cell(
        "traj = sol.simulate(runs, seed=2, moments=False)\n"
        "x2 = traj[traj['variable'] == 'x2']\n"
        "freq = x2.groupby('k')['value'].apply(lambda v: float(np.mean(v < 0.06)))\n"
        "freq.max(), 0.1"),
    new_markdown_cell(
        "## The turnpike\n\nA sweep over horizons; `st.turnpike` measures the moment distance of every "
        "step to the reference and counts the steps farther than `eps`. With a turnpike the counts stay "
        "bounded as $N$ grows."),
    new_code_cell(
        "horizons = [10, 20] if FAST else [10, 20, 40, 60]\n"
        "sw = st.sweep(reactor(memory=2), horizons, progress=False)\n"
        "tp = st.turnpike(sw, eps=1e-3)\n"
        "print(tp.reference)\n"
        "for N, g in tp.distances.groupby('N'):\n"
        "    plt.semilogy(g['k'], g['distance'], label=f'N = {N}')\n"
        "plt.xlabel('k')\n"
        "plt.ylabel('moment distance')\n"
        "plt.legend()\n"
        "tp.counts"),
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
