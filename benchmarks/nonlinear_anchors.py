"""The nonlinear anchors of the Galerkin PCE path: convergence in the degree and the memory, the
PCE moments against Monte Carlo of the true system, chance constraints on the true system, and a
turnpike across horizons.

The three problems (each with a random ``X0``, additive noise and a chance constraint):

- **reactor**: the isothermal Van de Vusse reactor of :mod:`bench_nonlinear` (rate constants
  ``k = (50, 100, 100)`` of the scaled isothermal model of the economic-MPC literature, explicit
  Euler with ``h = 0.002``); the stochastic data are stochtp's choices: ``X0 ~ N((0.4, 0.1),
  diag(0.02, 0.005)²)``, noise ``N(0, 0.002²)`` on ``x₁``, ``P[x₂ ≥ 0.06] ≥ 0.9``.
- **vanderpol**: ``ẋ₁ = x₂, ẋ₂ = −0.1(1 − x₁²)x₂ − x₁ + u``, explicit Euler with ``h = 0.1``
  (degree 3; RK4 would raise it to 81); stochtp's choices: ``X0 ~ N((1, 0), 0.1²I)``, noise
  ``N(0, 0.05²)`` on ``x₂``, cost ``x₁² + x₂² + 0.1u²`` (terminal ``x₁² + x₂²``),
  ``P[x₂ ≥ −0.6] ≥ 0.9``.
- **example1**: the paper's Example 1 (``x+ = a x + u + w``, ``X0 ~ U(0.6, 1.4)``, ``w ~ N(0,
  0.5²)``, cost ``E[u²]``, ``P[−2 ≤ x ≤ 2] ≥ 0.8``) with the uncertain gain ``a ~ U(1.8, 2.2)``.

Monte Carlo: 10⁴ runs of the true system under the causal policy (:meth:`PolynomialSolution.simulate`);
the standard errors of the sample mean and variance are ``σ/√n`` and ``√((m₄ − σ⁴)/n)``; the chance
constraints' violation frequencies carry a Clopper–Pearson interval at 95 %.

Writes ``results/nonlinear_convergence.csv`` (``problem, study, degree, memory, N, cost, variable,
mean_N, variance_N, truncation, build_s, solve_s``), ``results/nonlinear_mc.csv`` (``problem, degree,
memory, k, variable, pce_mean, mc_mean, mean_se, pce_variance, mc_variance, variance_se``),
``results/nonlinear_chance.csv`` (``problem, degree, memory, constraint, k, runs, violations,
frequency, ci_low, ci_high, allowed_risk``), ``results/nonlinear_turnpike.csv`` (``problem, N, k, distance``) and
``results/nonlinear_anchors.md``, the tables it also writes into ``docs/guide/nonlinear.md``.

Usage::

    python benchmarks/nonlinear_anchors.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))

from bench_nonlinear import reactor  # noqa: E402

import stochtp as st  # noqa: E402

RUNS = 10_000
SEED = 2027


def vanderpol(degree: int = 2, memory: int | None = 3) -> st.PolynomialOCP:
    h = 0.1

    def f(x, u, w, th):
        x1, x2 = x[0], x[1]
        return [x1 + h * x2, x2 + h * (-0.1 * (1 - x1 ** 2) * x2 - x1 + u[0]) + w[0]]

    return st.PolynomialOCP(f, x0=[st.Normal(1.0, 0.1), st.Normal(0.0, 0.1)], w=[st.Normal(0.0, 0.05)],
                            stage_cost=lambda x, u: x[0] ** 2 + x[1] ** 2 + 0.1 * u[0] ** 2,
                            terminal_cost=lambda x: x[0] ** 2 + x[1] ** 2,
                            chance=st.Chance(state="x2", lower=-0.6, prob=0.9), degree=degree, memory=memory,
                            state_names=["x1", "x2"], input_names=["u"])


def example1(degree: int = 2, memory: int | None = None) -> st.PolynomialOCP:
    return st.PolynomialOCP(lambda x, u, w, th: th[0] * x + u + w, x0=st.Uniform(0.6, 1.4), w=st.Normal(0, 0.5),
                            theta=st.Uniform(1.8, 2.2), stage_cost=lambda x, u: u[0] ** 2,
                            chance=st.Chance(state="x", lower=-2, upper=2, prob=0.8), degree=degree,
                            memory=memory, state_names=["x"], input_names=["u"], theta_names=["a"])


#: problem -> (builder, horizon, degree study at memory K, memory study at degree d, MC cases, turnpike case)
ANCHORS = {
    "reactor": (reactor, 20, ((1, 2, 3, 4), 2), ((1, 2, 3, 5, 8), 2), ((2, 2), (2, 5), (2, 10)), (2, 2)),
    "vanderpol": (vanderpol, 20, ((1, 2, 3), 2), ((1, 2, 3, 4, 6), 2), ((2, 2), (2, 4), (2, 6)), (2, 2)),
    "example1": (example1, 10, ((1, 2, 3, 4), 3), ((1, 2, 3, 5, None), 2), ((3, 3), (3, None)), (2, 2)),
}
TURNPIKE_HORIZONS = (10, 20, 40, 60, 100)
EPS = (1e-3, 1e-2)


def convergence(name: str) -> pd.DataFrame:
    build, N, (degrees, K), (memories, d), _, _ = ANCHORS[name]
    rows = []
    for study, cases in (("degree", [(dd, K) for dd in degrees]), ("memory", [(d, KK) for KK in memories])):
        for deg, mem in cases:
            sol = st.solve(build(deg, mem), N)
            last = sol.moments.query("k == @N")
            for r in last.itertuples():
                rows.append({"problem": name, "study": study, "degree": deg, "memory": mem if mem else N, "N": N,
                             "cost": sol.cost, "variable": r.variable, "mean_N": r.mean, "variance_N": r.variance,
                             "truncation": float(sol.truncation.sum()), "build_s": sol.stats["build_s"],
                             "solve_s": sol.stats["solve_s"]})
            print(name, study, deg, mem, f"cost {sol.cost:.10g}", flush=True)
    return pd.DataFrame(rows)


def monte_carlo(name: str, deg: int, mem: int | None) -> tuple[pd.DataFrame, pd.DataFrame]:
    build, N, _, _, _, _ = ANCHORS[name]
    p = build(deg, mem)
    sol = st.solve(p, N)
    traj = sol.simulate(RUNS, seed=SEED, moments=False)
    rows = []
    for (k, var), g in traj.groupby(["k", "variable"], sort=True):
        v = g["value"].to_numpy()
        m, s2 = v.mean(), v.var(ddof=1)
        m4 = np.mean((v - m) ** 4)
        pce = sol.moments.query("k == @k and variable == @var").iloc[0]
        rows.append({"problem": name, "degree": deg, "memory": mem if mem else N, "k": int(k), "variable": var,
                     "pce_mean": pce["mean"], "mc_mean": m, "mean_se": np.sqrt(s2 / v.size),
                     "pce_variance": pce["variance"], "mc_variance": s2,
                     "variance_se": np.sqrt(max(m4 - s2 ** 2, 0.0) / v.size)})
    wide = traj.pivot_table(index=["sample", "k"], columns="variable", values="value").reset_index()
    chance = []
    for row in p.chance_rows:
        for k in range(1, N + 1):
            y = wide.query("k == @k")[list(p.state_names)].to_numpy() @ row.c
            bad = np.zeros(y.size, dtype=bool)
            if row.lower is not None:
                bad |= y < row.lower
            if row.upper is not None:
                bad |= y > row.upper
            n, v = y.size, int(bad.sum())
            lo = stats.beta.ppf(0.025, v, n - v + 1) if v > 0 else 0.0
            hi = stats.beta.ppf(0.975, v + 1, n - v) if v < n else 1.0
            chance.append({"problem": name, "degree": deg, "memory": mem if mem else N, "constraint": row.label,
                           "k": k, "runs": n, "violations": v,
                           "frequency": v / n, "ci_low": lo, "ci_high": hi, "allowed_risk": 1 - row.prob})
    print(name, deg, mem, "monte carlo done", flush=True)
    return pd.DataFrame(rows), pd.DataFrame(chance)


def turnpike(name: str) -> tuple[pd.DataFrame, str, pd.DataFrame]:
    build, _, _, _, _, (deg, mem) = ANCHORS[name]
    sw = st.sweep(build(deg, mem), TURNPIKE_HORIZONS, progress=False)
    counts = []
    for eps in EPS:
        tp = st.turnpike(sw, eps=eps)
        counts.append(tp.counts.assign(problem=name, eps=eps, reference=tp.reference))
        print(name, "turnpike", eps, tp.counts["count"].tolist(), flush=True)
    return tp.distances.assign(problem=name, degree=deg, memory=mem), tp.reference, pd.concat(counts)


def _md(frame: pd.DataFrame, floatfmt: str = ".3g") -> str:
    cols = list(frame.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for r in frame.itertuples(index=False):
        cells = [format(v, floatfmt) if isinstance(v, float) else str(v) for v in r]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def tables(conv, mc, chance, counts, references) -> str:
    out = ["<!-- written by benchmarks/nonlinear_anchors.py from results/nonlinear_*.csv -->", ""]
    first = conv.groupby(["problem", "study", "degree", "memory"], sort=False).first().reset_index()
    first["Δcost"] = first.groupby(["problem", "study"])["cost"].diff().abs()
    show = first[["problem", "study", "degree", "memory", "cost", "Δcost", "variable", "mean_N", "variance_N",
                  "truncation"]]
    out += ["**Convergence** (cost, and the first state's mean and variance at `k = N`):", "", _md(show, ".6g"), ""]
    mc = mc.reset_index(drop=True)
    mc = mc.assign(abs_mean=(mc["pce_mean"] - mc["mc_mean"]).abs(),
                   z_mean=((mc["pce_mean"] - mc["mc_mean"]) / mc["mean_se"]).abs(),
                   z_variance=((mc["pce_variance"] - mc["mc_variance"]) / mc["variance_se"]).abs(),
                   rel_variance=((mc["pce_variance"] - mc["mc_variance"]) / mc["mc_variance"]).abs())
    summ = mc.groupby(["problem", "degree", "memory"], sort=False).agg(
        max_abs_mean_diff=("abs_mean", "max"), max_z_mean=("z_mean", "max"),
        max_rel_variance_diff=("rel_variance", "max"), max_z_variance=("z_variance", "max")).reset_index()
    out += [f"**PCE against Monte Carlo of the true system** ({RUNS} runs; `z` = difference over its standard "
            "error, max over `k` and the variables):", "", _md(summ), ""]
    ch = chance.groupby(["problem", "degree", "memory", "constraint"], sort=False).agg(
        allowed_risk=("allowed_risk", "first"), max_frequency=("frequency", "max"),
        max_ci_low=("ci_low", "max"), max_ci_high=("ci_high", "max")).reset_index()
    ch["met"] = ch["max_ci_low"] <= ch["allowed_risk"]
    out += ["**Chance constraints on the true system** (violation frequency over `k = 1..N`, Clopper–Pearson 95 %):",
            "", _md(ch), ""]
    cw = counts.pivot_table(index=["problem", "eps"], columns="N", values="count", sort=False).reset_index()
    cw.columns = ["problem", "eps"] + [f"N = {c}" for c in cw.columns[2:]]
    cw["reference"] = cw["problem"].map(references)
    out += ["**Turnpike**: steps with moment distance > eps to the reference, per horizon:", "", _md(cw), ""]
    return "\n".join(out)


def write_docs(text: str, page: Path = ROOT.parent / "docs" / "guide" / "nonlinear.md") -> None:
    """Put the tables between the page's markers ``<!-- anchors:start -->`` and ``<!-- anchors:end -->``."""
    doc = page.read_text(encoding="utf-8")
    start, end = "<!-- anchors:start -->", "<!-- anchors:end -->"
    head, rest = doc.split(start)
    _, tail = rest.split(end)
    page.write_text(head + start + "\n" + text + "\n" + end + tail, encoding="utf-8")


def main() -> None:
    t0 = time.perf_counter()
    conv, mcs, chances, dists, counts, refs = [], [], [], [], [], {}
    for name in ANCHORS:
        conv.append(convergence(name))
        for deg, mem in ANCHORS[name][4]:
            mc, ch = monte_carlo(name, deg, mem)
            mcs.append(mc)
            chances.append(ch)
        d, ref, c = turnpike(name)
        dists.append(d)
        counts.append(c)
        refs[name] = ref
    out = ROOT / "results"
    out.mkdir(exist_ok=True)
    conv, mc, chance = pd.concat(conv), pd.concat(mcs), pd.concat(chances)
    counts = pd.concat(counts)
    conv.to_csv(out / "nonlinear_convergence.csv", index=False)
    mc.to_csv(out / "nonlinear_mc.csv", index=False)
    chance.to_csv(out / "nonlinear_chance.csv", index=False)
    pd.concat(dists).to_csv(out / "nonlinear_turnpike.csv", index=False)
    counts.to_csv(out / "nonlinear_turnpike_counts.csv", index=False)
    text = tables(conv, mc, chance, counts, refs)
    (out / "nonlinear_anchors.md").write_text(text + "\n")
    write_docs(text)
    print(text)
    print(f"{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
