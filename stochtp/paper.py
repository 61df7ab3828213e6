"""The whole simulation study of the paper: problems, horizons, figures, frames and report.

:func:`run` solves the paper's three examples (and the motivating one) over the
paper's horizons, computes the optimal stationary pairs and the turnpike measures,
and writes to a directory:

* ``figures/fig01_*.png|pdf`` … ``fig12_*``: the twelve figures of the paper, plus
  ``figures/turnpike_distance`` and ``figures/turnpike_count``;
* ``frames/<figure>_<frame>.parquet|csv``: every frame behind each figure (tidy, long);
* ``frames/report_*``: the tables behind the report (the chance-constraint audit, the
  dissipativity certificate);
* ``report.md``: optimal costs per horizon, the stationary pairs, the turnpike counts,
  the dissipativity certificate and the chance-constraint audit.

>>> import tempfile, stochtp.paper as paper
>>> result = paper.run(tempfile.mkdtemp(), fast=True, progress=False)  # doctest: +SKIP
>>> sorted(result.figures)[:2]                                          # doctest: +SKIP
['fig01_motivating', 'fig02_scalar_samples']
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from tqdm import tqdm

from . import examples, plotting
from .errors import ProblemError
from .problem import StochasticLQ
from .solution import Solution
from .solve import solve
from .sweep import Sweep, sweep

__all__ = ["StudyConfig", "PaperResult", "config", "run", "sample_frame", "aggregated_coefficients",
           "pdf_frame", "turnpike_frames", "turnpike_distance_figure", "dissipativity_frame", "PAPER_FIGURES"]


# -- what the study computes ------------------------------------------------------------------------
@dataclass(frozen=True)
class StudyConfig:
    """The sizes of the study (the paper's by default; :func:`config` ``(fast=True)`` is smaller).

    Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    horizons : dict
        Example name → horizons of its sweep.
    realisations : int
        Sample trajectories per horizon (Figs. 2, 6, 10).
    histogram_samples : int
        Samples behind each histogram (Figs. 4, 5, 8, 12).
    pdf_horizon : int
        The horizon of the distribution figures.
    pdf_steps : tuple of int
        The steps ``k`` of Figs. 5, 8, 12.
    stationary_step : int
        The step of Fig. 4.
    fixed_noise_horizons : tuple of int
        Horizons of the fixed-noise experiment (Fig. 9).
    initial_states : int or None
        Fig. 9: ``None`` pairs every horizon with its own realisation of ``X0`` (as in the
        paper); an integer runs every horizon from that many realisations.
    eps : dict
        Example name → turnpike threshold on the moment distance.
    l2_eps : float
        Threshold on the pathwise L² distance of the dissipativity certificate (the measured
        count and the certified bound, at the longest horizon of each sweep).
    seed : int
        The seed of the samples and of the fixed-noise experiment.
    """

    horizons: dict[str, tuple[int, ...]]
    realisations: int = 16
    histogram_samples: int = 10_000
    pdf_horizon: int = 50
    pdf_steps: tuple[int, ...] = (0, 10, 20, 30, 40, 50)
    stationary_step: int = 25
    fixed_noise_horizons: tuple[int, ...] = (20, 40, 60, 80)
    initial_states: int | None = None
    # the CSTR's slow mode (eigenvalue 0.88) makes its turnpike shallow: ε = 0.05 on E[x_B] ~ 0.1
    eps: dict[str, float] = field(default_factory=lambda: {"scalar_noise": 1e-2, "cstr": 5e-2,
                                                            "cstr_variance": 5e-2})
    l2_eps: float = 5e-2
    seed: int = 2020


def config(fast: bool = False) -> StudyConfig:
    """Give the sizes of the paper's study, or of a smaller version of it with the same twelve figures.

    Parameters
    ----------
    fast : bool
        ``False``: the paper's study; ``True``: every other horizon, fewer fixed-noise horizons.

    Returns
    -------
    StudyConfig
        The sizes.

    Examples
    --------
    >>> config(fast=True).horizons["cstr"]
    (10, 30, 50, 70)
    """
    horizons = dict(examples.PAPER_HORIZONS)
    if not fast:
        return StudyConfig(horizons=horizons)
    return StudyConfig(horizons={name: hs[::2] for name, hs in horizons.items()},
                       fixed_noise_horizons=(20, 40, 80))


#: The stems of the twelve figure files of the paper (Figs. 1-12), in order.
PAPER_FIGURES = ("fig01_motivating", "fig02_scalar_samples", "fig03_scalar_coefficients",
                 "fig04_scalar_stationary_pdf", "fig05_scalar_pdfs", "fig06_cstr_samples", "fig07_cstr_moments",
                 "fig08_cstr_pdfs", "fig09_cstr_fixed_noise", "fig10_cstr_variance_samples",
                 "fig11_cstr_variance_moments", "fig12_cstr_variance_pdfs")

EXAMPLES: dict[str, Callable[[], StochasticLQ]] = {
    "motivating": examples.motivating, "scalar_noise": examples.scalar_noise,
    "cstr": examples.cstr, "cstr_variance": examples.cstr_variance,
}

TITLES = {"motivating": "Motivating example", "scalar_noise": "Example 1 (scalar)",
          "cstr": "Example 2 (CSTR)", "cstr_variance": r"Example 3 (CSTR, $\gamma = 10^4$)"}


# -- frames ---------------------------------------------------------------------------------------------
def _solutions(source: Sweep | dict[int, Solution] | Solution) -> dict[int, Solution]:
    if isinstance(source, Sweep):
        if source.grid:
            raise ProblemError("source: expected a sweep over horizons only; select one grid point "
                               "(a dict N → Solution) from a sweep with a parameter grid")
        return dict(source.solutions)
    if isinstance(source, Solution):
        return {source.N: source}
    if isinstance(source, dict) and all(isinstance(s, Solution) for s in source.values()):
        return dict(source)
    raise ProblemError(f"source: expected a st.Sweep, a Solution or a dict N → Solution, "
                       f"got {type(source).__name__}")


def sample_frame(source: Sweep | Solution, n: int = 16, seed: int = 0) -> pd.DataFrame:
    """``n`` realisations per horizon: frame ``N, sample, k, variable, value``.

    Horizon ``N`` uses the seed ``seed + N``, so adding a horizon leaves the others unchanged.

    Parameters
    ----------
    source : Sweep, Solution or dict
        A :class:`~stochtp.Sweep` over horizons only, one :class:`~stochtp.Solution`, or a dict
        ``N → Solution``.
    n : int
        Realisations per horizon.
    seed : int
        The base seed.

    Returns
    -------
    DataFrame
        ``N, sample, k, variable, value``.

    Examples
    --------
    >>> import stochtp as st
    >>> f = sample_frame(st.sweep(st.examples.scalar_noise(), [3, 6], progress=False), n=2)
    >>> f["N"].unique().tolist(), f["sample"].unique().tolist()
    ([3, 6], [0, 1])
    """
    sols = _solutions(source)
    frames = [sols[N].sample(n, seed=seed + N).assign(N=N) for N in sorted(sols)]
    out = pd.concat(frames, ignore_index=True)
    return out[["N", "sample", "k", "variable", "value"]]


def aggregated_coefficients(source: Sweep | Solution) -> pd.DataFrame:
    """Aggregate the noise of the monic PCE coefficients to ``z_Σ^w`` (Fig. 3).

    See :func:`stochtp.plotting.aggregate_noise`.

    Parameters
    ----------
    source : Sweep, Solution or dict
        A :class:`~stochtp.Sweep` over horizons only, one :class:`~stochtp.Solution`, or a dict
        ``N → Solution``.

    Returns
    -------
    DataFrame
        ``N, k, variable, coefficient, value``.

    Examples
    --------
    >>> import stochtp as st
    >>> f = aggregated_coefficients(st.solve(st.examples.scalar_noise(), 6))
    >>> round(float(f.query("k == 0 and variable == 'x' and coefficient == '1'")["value"].iloc[0]), 12)
    0.8
    """
    sols = _solutions(source)
    longest = sols[max(sols)]
    monic = pd.concat([sols[N].coefficient_frame("monic").assign(N=N) for N in sorted(sols)],
                      ignore_index=True)
    out = plotting.aggregate_noise(monic, longest.basis)
    return out[["N", "k", "variable", "coefficient", "value"]]


def _grid(values: np.ndarray, points: int) -> np.ndarray:
    lo, hi = np.percentile(values, [0.01, 99.99])
    pad = 0.15 * (hi - lo)
    return np.linspace(lo - pad, hi + pad, points)


def pdf_frame(solution: Solution, variables: Sequence[str], steps: Sequence[int], samples: pd.DataFrame,
              points: int = 301) -> pd.DataFrame:
    """Exact densities ``Solution.pdf`` on a grid covering the samples: ``k, variable, x, density``.

    Parameters
    ----------
    solution : Solution
        The solution whose densities are evaluated.
    variables : list of str
        The states and inputs.
    steps : list of int
        The steps ``k``.
    samples : DataFrame
        ``k, variable, value`` (e.g. ``solution.sample(10_000)``): the grid spans their range.
    points : int
        Grid points per variable and step.

    Examples
    --------
    >>> import stochtp as st
    >>> sol = st.solve(st.examples.scalar_noise(), 12)
    >>> f = pdf_frame(sol, ["x"], [0, 6], sol.sample(1000, seed=0))
    >>> f["k"].unique().tolist(), round(float(f.query("k == 0")["density"].max()), 6)  # U[0.6, 1.4]
    ([0, 6], 1.25)
    """
    if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or points < 2:
        raise ProblemError(f"points: expected an integer >= 2, got {points!r}")
    rows = []
    for var in variables:
        for k in steps:
            vals = samples.loc[(samples["variable"] == var) & (samples["k"] == k), "value"].to_numpy()
            if vals.size == 0:
                raise ProblemError(f"samples: no samples of {var!r} at k = {k} to span the density's grid")
            x = _grid(vals, points)
            rows.append(pd.DataFrame({"k": k, "variable": var, "x": x, "density": solution.pdf(var, k, x)}))
    return pd.concat(rows, ignore_index=True)


def _solve(problem: StochasticLQ, N: int) -> Solution:
    return solve(problem, N)  # the fastest exact method ("auto")


# -- the run ------------------------------------------------------------------------------------------------
@dataclass
class PaperResult:
    """What :func:`run` wrote.

    Each parameter is kept as the attribute of the same name.

    Parameters
    ----------
    out : Path
        The output directory.
    figures : dict
        Figure name → list of files (PNG, PDF).
    frames : dict
        Frame name → list of files (Parquet, CSV).
    report : Path
        The report, ``out/report.md``.
    sweeps : dict
        Example name → :class:`~stochtp.sweep.Sweep`.
    seconds : float
        The time taken, in seconds.
    """

    out: Path
    figures: dict[str, list[Path]] = field(default_factory=dict)
    frames: dict[str, list[Path]] = field(default_factory=dict)
    report: Path | None = None
    sweeps: dict[str, Sweep] = field(default_factory=dict)
    seconds: float = 0.0


def _draw(name: str, draw: Callable, args: tuple, kwargs: dict, fig_dir: Path) -> list[Path]:
    """Build one figure and save it as PNG and PDF (runs in a worker process)."""
    made = draw(*args, **kwargs)
    fig = made if isinstance(made, Figure) else made.figure
    # lay the figure out once, then draw it twice (PNG, PDF) without re-running the layout
    fig.draw_without_rendering()
    fig.set_layout_engine("none")
    paths = []
    for ext in ("png", "pdf"):
        path = fig_dir / f"{name}.{ext}"
        fig.savefig(path, dpi=200)
        paths.append(path)
    return paths


class _Writer:
    """Writes frames at once and figures through ``executor`` (or inline without one)."""

    def __init__(self, out: Path, result: PaperResult, executor: Executor | None):
        self.fig_dir, self.frame_dir = out / "figures", out / "frames"
        self.fig_dir.mkdir(parents=True, exist_ok=True)
        self.frame_dir.mkdir(parents=True, exist_ok=True)
        self.result, self.executor = result, executor
        self.pending: dict[str, Future] = {}
        self.bar = None  # a tqdm bar, advanced once per figure written

    def figure(self, name: str, draw: Callable, *args, **kwargs) -> None:
        """Draw ``draw(*args, **kwargs)`` (a Figure or an Axes) to ``figures/name.png|pdf``."""
        if self.executor is None:
            self.result.figures[name] = _draw(name, draw, args, kwargs, self.fig_dir)
            self._done(name)
        else:
            self.pending[name] = self.executor.submit(_draw, name, draw, args, kwargs, self.fig_dir)

    def _done(self, name: str) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(name)
            self.bar.update(1)

    def wait(self) -> None:
        names = {future: name for name, future in self.pending.items()}
        for future in as_completed(names):
            self.result.figures[names[future]] = future.result()  # re-raises a drawing error here
            self._done(names[future])
        self.result.figures = dict(sorted(self.result.figures.items()))
        self.pending.clear()

    def frames(self, figure: str, **frames: pd.DataFrame) -> None:
        for label, frame in frames.items():
            name = f"{figure}_{label}"
            frame = frame.reset_index(drop=True)
            pq, csv = self.frame_dir / f"{name}.parquet", self.frame_dir / f"{name}.csv"
            frame.to_parquet(pq, index=False)
            frame.to_csv(csv, index=False)
            self.result.frames[name] = [pq, csv]


def run(out: str | Path = "stochtp-paper", *, fast: bool = False, progress: bool = True,
        cfg: StudyConfig | None = None, workers: int = 0) -> PaperResult:
    """Rerun the whole study and write figures, frames and ``report.md`` to ``out``.

    Parameters
    ----------
    out : path
        Output directory (created).
    fast : bool
        The smaller study of :func:`config` (same figures, fewer horizons).
    progress : bool
        Show a tqdm progress bar (on stderr).
    cfg : StudyConfig, optional
        Overrides ``fast``.
    workers : int
        Processes that draw the figures while the study goes on; ``0`` (default) draws
        them in this process (``stochtp paper`` uses 2 on a machine with 2 or more cores:
        1.6× faster in benchmarks/bench_paper.py).

    Returns
    -------
    PaperResult
        The files written, the sweeps and the time taken.
    """
    t0 = time.perf_counter()
    if cfg is not None and not isinstance(cfg, StudyConfig):
        raise ProblemError(f"cfg: expected a StudyConfig (stochtp.paper.config()), got {type(cfg).__name__}")
    cfg = cfg or config(fast)
    try:
        out = Path(out)
    except TypeError:
        raise ProblemError(f"out: expected a directory path, got {out!r}") from None
    if out.exists() and not out.is_dir():
        raise ProblemError(f"out: expected a directory, but {str(out)!r} is an existing file")
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 0:
        raise ProblemError(f"workers: expected a non-negative integer, got {workers!r}")
    with ProcessPoolExecutor(workers) if workers else nullcontext() as executor:
        return _run(out, cfg, progress, executor, t0)


def _run(out: Path, cfg: StudyConfig, progress: bool, executor, t0: float) -> PaperResult:
    from .stationary import stationary  # the analysis floor
    from .turnpike import fixed_noise_experiment, turnpike

    result = PaperResult(out)
    write = _Writer(out, result, executor)
    steps = ["motivating", "scalar_noise sweep", "fig02-03", "fig04-05", "cstr sweep", "fig06-09",
             "cstr_variance sweep", "fig10-12", "turnpike", "dissipativity", "audit"]
    figures = len(PAPER_FIGURES) + 2
    bar = tqdm(total=len(steps) + figures, desc="stochtp paper", unit="step", disable=not progress)
    write.bar = bar

    def tick(label: str):
        bar.set_postfix_str(label)
        bar.update(1)

    problems = {name: make() for name, make in EXAMPLES.items()}
    stat = {name: stationary(problems[name]) for name in ("scalar_noise", "cstr", "cstr_variance")}

    # Fig. 1: the deterministic motivating example
    sw = result.sweeps["motivating"] = sweep(problems["motivating"], cfg.horizons["motivating"], progress=False)
    frame = sw.moments[["N", "k", "variable", "mean"]].rename(columns={"mean": "value"})
    write.frames("fig01_motivating", trajectories=frame)
    write.figure("fig01_motivating", plotting.horizon_trajectories, sw.moments)
    tick("fig01")

    # Example 1: Figs. 2-5
    P1 = problems["scalar_noise"]
    sw = result.sweeps["scalar_noise"] = sweep(P1, cfg.horizons["scalar_noise"], progress=False)
    tick("scalar sweep")
    S = sample_frame(sw, cfg.realisations, cfg.seed)
    write.frames("fig02_scalar_samples", samples=S)
    write.figure("fig02_scalar_samples", plotting.sample_trajectories, S)
    C = aggregated_coefficients(sw)
    write.frames("fig03_scalar_coefficients", coefficients=C)
    write.figure("fig03_scalar_coefficients", plotting.coefficient_trajectories, C)
    tick("fig02-03")
    _distribution_figures(write, P1, stat["scalar_noise"], cfg, ["x"], "04_scalar_stationary_pdf",
                          "05_scalar_pdfs", solutions=result.sweeps["scalar_noise"].solutions)
    tick("fig04-05")

    # Example 2 (CSTR): Figs. 6-9; Example 3 (variance penalty): Figs. 10-12
    for name, first in (("cstr", 6), ("cstr_variance", 10)):
        P = problems[name]
        sw = result.sweeps[name] = sweep(P, cfg.horizons[name], progress=False)
        tick(f"{name} sweep")
        label = "cstr" if name == "cstr" else "cstr_variance"
        S = sample_frame(sw, cfg.realisations, cfg.seed)
        write.frames(f"fig{first:02d}_{label}_samples", samples=S)
        write.figure(f"fig{first:02d}_{label}_samples", plotting.sample_trajectories, S)
        M = sw.moments
        write.frames(f"fig{first + 1:02d}_{label}_moments", moments=M, stationary=stat[name].moments)
        write.figure(f"fig{first + 1:02d}_{label}_moments", plotting.moment_trajectories, M,
                     stationary=stat[name].moments)
        _distribution_figures(write, P, stat[name], cfg, list(P.state_names), None,
                              f"{first + 2:02d}_{label}_pdfs", solutions=sw.solutions)
        if name == "cstr":
            hs = cfg.fixed_noise_horizons
            F = fixed_noise_experiment(P, hs, cfg.initial_states or len(hs), cfg.seed,
                                       pairing="zip" if cfg.initial_states is None else "product",
                                       solutions={N: s for N, s in sw.solutions.items() if N in hs} or None)
            write.frames("fig09_cstr_fixed_noise", trajectories=F)
            write.figure("fig09_cstr_fixed_noise", plotting.fixed_noise, F)
        tick(f"fig{first:02d}-{first + 2 + (name == 'cstr'):02d}")

    # the turnpike measures
    measures = {}
    for name in ("scalar_noise", "cstr", "cstr_variance"):
        measures[name] = turnpike(result.sweeps[name], stat[name], eps=cfg.eps[name], metric="moments")
    _turnpike_figures(write, measures, cfg)
    tick("turnpike")
    certificate = dissipativity_frame(result.sweeps, cfg.l2_eps, stat)
    write.frames("report_dissipativity", certificate=certificate)
    tick("dissipativity")
    audits = _audits(result, cfg)
    write.frames("report_audit", constraints=pd.concat([a.assign(N=N) for N, a in audits.items()],
                                                       ignore_index=True))
    tick("audit")
    write.wait()

    result.seconds = time.perf_counter() - t0
    result.report = _report(out, result, cfg, stat, measures, audits, certificate)
    bar.close()
    return result


def _distribution_figures(write: _Writer, problem, stationary, cfg: StudyConfig, variables, stationary_fig,
                          ridges_fig, solutions: dict[int, Solution]) -> None:
    """Figs. 4/5 (8, 12): samples of the ``pdf_horizon`` solution against exact densities."""
    N = cfg.pdf_horizon
    sol = solutions.get(N) or _solve(problem, N)
    Xs, _ = sol.sample_arrays(cfg.histogram_samples, seed=cfg.seed)
    idx = [problem.state_names.index(v) for v in variables]
    steps = [k for k in cfg.pdf_steps if k <= N]
    samples = pd.DataFrame({
        "sample": np.tile(np.repeat(np.arange(Xs.shape[0]), len(idx)), len(steps)),
        "k": np.repeat(steps, Xs.shape[0] * len(idx)),
        "variable": np.tile(np.asarray(variables, dtype=object), Xs.shape[0] * len(steps)),
        "value": np.concatenate([Xs[:, k, idx].ravel() for k in steps]),
    })
    pdfs = pdf_frame(sol, variables, steps, samples)
    st_pdf = pd.concat([pd.DataFrame({"variable": v, "x": x, "density": stationary.pdf(v, x)})
                        for v in variables
                        for x in [np.linspace(pdfs.loc[pdfs["variable"] == v, "x"].min(),
                                              pdfs.loc[pdfs["variable"] == v, "x"].max(), 301)]],
                       ignore_index=True)
    if stationary_fig is not None:
        k = cfg.stationary_step
        Sk = pd.DataFrame({"sample": np.arange(Xs.shape[0]), "k": k, "variable": variables[0],
                           "value": Xs[:, k, idx[0]]})
        name = f"fig{stationary_fig}"
        write.frames(name, samples=Sk, stationary_pdf=st_pdf[st_pdf["variable"] == variables[0]])
        write.figure(name, plotting.pdf_histogram, Sk, st_pdf, variables[0], k=k, pdf_label="stationary PDF",
                     title=f"$N = {N}$, $k = {k}$")
    name = f"fig{ridges_fig}"
    write.frames(name, samples=samples, pdf=pdfs, stationary_pdf=st_pdf)
    write.figure(name, plotting.pdf_ridges, samples, pdfs, variables, stationary=st_pdf, title=f"$N = {N}$")


def _turnpike_figures(write: _Writer, measures: dict, cfg: StudyConfig) -> None:
    distances, counts = [], []
    for name, m in measures.items():
        d, c = turnpike_frames(m)
        distances.append(d.assign(example=name))
        counts.append(c.assign(example=name))
    D, Cn = pd.concat(distances, ignore_index=True), pd.concat(counts, ignore_index=True)
    write.frames("turnpike_distance", distance=D)
    write.figure("turnpike_distance", turnpike_distance_figure, D, {n: cfg.eps[n] for n in measures})
    write.frames("turnpike_count", count=Cn)
    write.figure("turnpike_count", plotting.turnpike_count, Cn.assign(example=Cn["example"].map(TITLES)),
                 hue="example")


def turnpike_distance_figure(distance: pd.DataFrame, eps: dict[str, float]) -> Figure:
    """One log-scale panel of :func:`stochtp.plotting.turnpike_distance` per example.

    Parameters
    ----------
    distance : DataFrame
        ``example, N, k, distance``.
    eps : dict
        Example name → threshold.
    """
    import matplotlib as mpl

    with mpl.rc_context(plotting.STYLE):
        fig = Figure(figsize=(plotting.WIDTH, 2.9), layout="constrained")
        axes = fig.subplots(1, len(eps), squeeze=False)[0]
        for i, (ax, name) in enumerate(zip(axes, eps, strict=True)):
            d = distance[distance["example"] == name]
            plotting.turnpike_distance(d, eps=eps[name], ax=ax,
                                       ylabel="moment distance to the stationary pair" if i == 0 else "")
            ax.set_title(TITLES.get(name, name))
    return fig


def turnpike_frames(measure) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Give the ``N, k, distance`` frame and the ``N, count, steps`` frame of ``st.turnpike(...)``.

    Parameters
    ----------
    measure : Turnpike
        The result of :func:`stochtp.turnpike`.

    Returns
    -------
    distance : DataFrame
        Its ``distances``.
    count : DataFrame
        Its ``counts``.

    Examples
    --------
    >>> import stochtp as st
    >>> p = st.examples.scalar_noise()
    >>> distance, count = turnpike_frames(st.turnpike(st.sweep(p, [10, 20], progress=False), st.stationary(p)))
    >>> list(count.columns)
    ['N', 'count', 'steps']
    """
    try:
        return measure.distances, measure.counts
    except AttributeError:
        raise ProblemError(f"measure: expected the result of st.turnpike, got {type(measure).__name__}") from None


def dissipativity_frame(sources: dict, eps: float, stationaries: dict | None = None) -> pd.DataFrame:
    """The dissipativity certificate of each problem, and at one horizon the certified bound next
    to the measured count (see :func:`stochtp.dissipativity`).

    Parameters
    ----------
    sources : dict
        Name → a :class:`~stochtp.sweep.Sweep` over horizons, a dict ``N → Solution`` or one
        Solution; its longest horizon is the one measured.
    eps : float
        Threshold on the pathwise L² distance ``‖X(k) - X^s(k)‖_L2``.
    stationaries : dict, optional
        Name → the problem's :class:`~stochtp.stationary.Stationary` (computed where missing).

    Returns
    -------
    DataFrame
        One row per name: ``example``, the verdict ``strict``, ``alpha`` (NaN when not strict),
        ``applies``, ``reason`` (empty when strict and applicable), the horizon ``N``, ``eps``,
        ``count`` (the states ``k ∈ 0..N`` farther than ``eps`` from the coupled stationary
        process), ``bound`` (:meth:`~stochtp.Dissipativity.bound`, an upper bound on ``count``
        that does not grow with ``N``; NaN where there is no certificate) and ``supply``
        (``J_N - Nℓ^s + λ_Y(0) - λ_Y(N)``, the sum of the augmented rotated costs; NaN likewise).

    Examples
    --------
    >>> import stochtp as st
    >>> f = dissipativity_frame({"cstr": st.solve(st.examples.cstr(), 40)}, eps=0.05)
    >>> row = f.iloc[0]
    >>> bool(row["strict"]), bool(row["alpha"] > 0), int(row["N"]), bool(row["count"] <= row["bound"])
    (True, True, 40, True)
    """
    from .dissipativity import check_eps, dissipativity

    eps = check_eps(eps)
    if not isinstance(sources, dict):
        raise ProblemError(f"sources: expected a dict name → sweep or solutions, got {type(sources).__name__}")
    stationaries = stationaries or {}
    rows = []
    for name, source in sources.items():
        sols = _solutions(source)
        sol = sols[max(sols)]
        d = dissipativity(sol.problem, stationaries.get(name))
        count = int((d.distance(sol)["state_l2"] > eps).sum())
        certified = d.strict and d.applies
        rows.append({"example": name, "strict": bool(d.strict),
                     "alpha": float(d.alpha) if d.strict else np.nan, "applies": bool(d.applies),
                     "reason": d.reason, "N": int(sol.N), "eps": eps, "count": count,
                     "bound": float(d.bound(sol, eps)) if certified else np.nan,
                     "supply": d.supply(sol) if certified else np.nan})
    return pd.DataFrame(rows, columns=["example", "strict", "alpha", "applies", "reason", "N", "eps", "count",
                                       "bound", "supply"])


def _markdown(frame: pd.DataFrame, floatfmt: str = ".6g") -> str:
    cols = list(frame.columns)
    lines = ["| " + " | ".join(map(str, cols)) + " |", "|" + "---|" * len(cols)]
    for row in frame.itertuples(index=False):
        cells = [format(v, floatfmt) if isinstance(v, (float, np.floating)) else str(v) for v in row]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _audits(result: PaperResult, cfg: StudyConfig) -> dict[int, pd.DataFrame]:
    """``Solution.constraint_report`` of Example 1 at every horizon of its sweep and at ``pdf_horizon``."""
    sw1 = result.sweeps["scalar_noise"]
    sols = dict(sw1.solutions)
    if cfg.pdf_horizon not in sols:
        sols[cfg.pdf_horizon] = _solve(sw1.problem, cfg.pdf_horizon)
    return {N: sols[N].constraint_report(n_samples=10_000, seed=cfg.seed) for N in sorted(sols)}


def _report(out: Path, result: PaperResult, cfg: StudyConfig, stat: dict, measures: dict,
            audits: dict[int, pd.DataFrame], certificate: pd.DataFrame) -> Path:
    parts = ["# stochtp: the turnpike study of Ou, Baumann, Grüne & Faulwasser, rerun", "",
             f"Computed in {result.seconds:.1f} s. Figures in `figures/`, the frames behind them in `frames/`.", ""]
    parts += ["## Optimal costs per horizon", ""]
    for name, sw in result.sweeps.items():
        s = sw.summary[["N", "cost", "status", "iterations", "solve_s"]]
        parts += [f"### {TITLES[name]}", "", _markdown(s), ""]
    parts += ["## Optimal stationary pairs", ""]
    for name, s in stat.items():
        parts += [f"### {TITLES[name]}", "", f"Stage cost {s.stage_cost:.6g}; gain K = "
                  f"{np.array2string(np.asarray(s.gain), precision=4)}; active constraints: "
                  f"{', '.join(map(str, s.active)) or 'none'}.", "", _markdown(s.moments), ""]
    parts += ["## Turnpike counts", "",
              "`count`: the number of steps k (out of `steps`) at which the moments of the solution are "
              "farther than ε from those of the stationary pair (max over the states and inputs of "
              "|ΔE| and |ΔV|); bounded in N when there is a turnpike (Grüne & Guglielmi). "
              "The fitted bound distance(k) ≤ C (q^k + q^(N−k)) follows each table.", ""]
    for name, m in measures.items():
        _, c = turnpike_frames(m)
        parts += [f"### {TITLES[name]} (ε = {cfg.eps[name]:g})", "", _markdown(c), "",
                  f"Rate q = {m.rate.q:.4g}, C = {m.rate.C:.4g}: "
                  f"{'a turnpike' if m.rate.turnpike else 'no turnpike'}.", ""]
    parts += _certificate_section(certificate)
    parts += ["## Chance-constraint audit", "",
              f"{TITLES['scalar_noise']}: the chance constraint P[-2 ≤ x(k) ≤ 2] ≥ 0.8, tightened to "
              "mean ± 3·std inside the bounds (Cantelli, distribution-free). `margin` is the distance of "
              "mean ± λ·std to the nearest bound (≥ 0 when the tightened constraint holds), `exact` the "
              "probability from the exact density, `mc` the fraction of 10⁴ samples inside the bounds with its "
              "95 % Wilson interval.", ""]
    rows = []
    for N, audit in sorted(audits.items()):
        worst = audit.loc[audit["exact"].idxmin()]
        rows.append({"N": N, "min margin": audit["margin"].min(), "min exact": audit["exact"].min(),
                     "at k": int(worst["k"]), "min mc": audit["mc"].min(), "prob": audit["prob"].iloc[0],
                     "exact ≥ prob": bool((audit["exact"] >= audit["prob"] - 1e-9).all()),
                     # the exact probability inside the Monte Carlo interval (widened by 0.005) at every k
                     "exact ≈ mc": bool(((audit["exact"] >= audit["ci_low"] - 5e-3)
                                         & (audit["exact"] <= audit["ci_high"] + 5e-3)).all())})
    parts += ["Per horizon, the worst step:", "", _markdown(pd.DataFrame(rows)), ""]
    cols = ["label", "k", "side", "mean", "std", "margin", "prob", "exact", "mc", "ci_low", "ci_high"]
    # one row per constraint and step: its side nearest to the bound
    audit = audits[cfg.pdf_horizon].sort_values("margin", kind="stable").drop_duplicates(["constraint", "k"])
    parts += [f"N = {cfg.pdf_horizon}, the five steps of smallest exact probability:", "",
              _markdown(audit.nsmallest(5, "exact")[[c for c in cols if c in audit.columns]]), ""]
    path = out / "report.md"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path


def _certificate_section(certificate: pd.DataFrame) -> list[str]:
    """The report's section on the dissipativity certificate (frame of :func:`dissipativity_frame`)."""
    parts = ["## Dissipativity certificate", "",
             "Strict dissipativity in L² with respect to the optimal stationary process (`st.dissipativity`): "
             "`strict` when a storage bounded below makes the rotated stage cost at least α‖δz‖²_L2, δz the "
             "deviation of (X(k), U(k)) from the stationary process driven by the same noise; `applies` when no "
             "chance constraint binds at the stationary optimum. At the longest horizon N of each sweep, `count` "
             "is the number of steps k ∈ {0..N} with ‖X(k) − X^s(k)‖_L2 > ε (`frames/report_dissipativity_"
             "certificate`), `bound` the certified bound ⌊(J_N − Nℓ^s + λ_Y(0) − λ_Y(N)) / (αε²)⌋ + 1, which "
             "does not grow with N; empty where there is no certificate. The motivating example and Example 1 "
             "have a turnpike all the same: their state constraint bounds the mode the cost does not see, a "
             "certificate that is not built here.", ""]
    table = certificate.assign(example=certificate["example"].map(lambda n: TITLES.get(n, n)),
                               alpha=certificate["alpha"].map(lambda a: "" if np.isnan(a) else f"{a:.4g}"),
                               bound=certificate["bound"].map(lambda b: "" if np.isnan(b) else str(int(b))))
    parts += [_markdown(table[["example", "strict", "alpha", "applies", "N", "eps", "count", "bound"]]), ""]
    for row in certificate.itertuples(index=False):
        if row.reason:
            parts += [f"- {TITLES.get(row.example, row.example)}: {row.reason}."]
    return parts + [""]
