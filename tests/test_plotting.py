"""stochtp.plotting: every figure draws exactly the numbers of its frame, labels its axes,
and rejects bad input with a ProblemError."""

import matplotlib
import matplotlib.image

matplotlib.use("Agg")

import numpy as np
import pandas as pd
import pytest
import scipy.linalg as sla
from matplotlib.axes import Axes
from matplotlib.figure import Figure

import stochtp as st
from stochtp import paper, plotting


@pytest.fixture(scope="module")
def scalar_sweep():
    return st.sweep(st.examples.scalar_noise(), [6, 12, 24])


@pytest.fixture(scope="module")
def cstr_sweep():
    return st.sweep(st.examples.cstr(), [10, 20])


def _lines(ax):
    return [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 1]


def test_symbol():
    assert plotting.symbol("x") == "$x$"
    assert plotting.symbol("xA") == "$x_{A}$"
    assert plotting.symbol("x_1") == "$x_{1}$"
    assert plotting.symbol("temperature of 2") == "temperature of 2"


def test_aggregate_noise_matches_moments_and_the_riccati_turnpike(scalar_sweep):
    agg = paper.aggregated_coefficients(scalar_sweep)
    sol = scalar_sweep[24]
    x = agg[(agg["N"] == 24) & (agg["variable"] == "x")].pivot(index="k", columns="coefficient", values="value")
    # the paper's monic coefficient of phi_1 = xi - 0.5 at k = 0 is x_max - x_min
    assert x.loc[0, "1"] == pytest.approx(1.4 - 0.6, rel=1e-12)
    assert x.loc[0, "w"] == 0.0
    # variance from the aggregated monic coefficients (<phi_1, phi_1> = 1/12, Hermite noise norm 1)
    var = x["1"] ** 2 / 12 + x["w"] ** 2
    np.testing.assert_allclose(var.to_numpy(), sol.state_variance[:, 0], rtol=1e-9, atol=1e-12)
    # in the middle, the noise part is the stationary std of x+ = (2 - K) x + w, K from the DARE
    P = sla.solve_discrete_are(np.array([[2.0]]), np.array([[1.0]]), np.array([[0.0]]), np.array([[1.0]]))
    K = (P / (1 + P) * 2).item()
    stat_var = sla.solve_discrete_lyapunov(np.array([[2 - K]]), np.array([[0.25]])).item()
    assert x.loc[12, "w"] == pytest.approx(np.sqrt(stat_var), rel=1e-4)
    assert set(agg["coefficient"]) == {"0", "1", "w"}


def test_aggregate_noise_bad_input(scalar_sweep):
    coef = scalar_sweep[6].coefficient_frame("monic")
    with pytest.raises(st.ProblemError, match="basis"):
        plotting.aggregate_noise(coef, scalar_sweep[6].basis.drop(columns="source"))
    with pytest.raises(st.ProblemError, match="coefficients"):
        plotting.aggregate_noise(coef.drop(columns="value"), scalar_sweep[6].basis)
    with pytest.raises(st.ProblemError, match="missing basis"):
        plotting.aggregate_noise(scalar_sweep[24].coefficient_frame("monic"), scalar_sweep[6].basis)


def test_horizon_trajectories_draws_the_frame():
    sw = st.sweep(st.examples.motivating(), [3, 6, 9])
    fig = plotting.horizon_trajectories(sw.moments)
    assert isinstance(fig, Figure)
    ax_x, ax_u = fig.axes
    assert (ax_x.get_ylabel(), ax_u.get_ylabel(), ax_x.get_xlabel()) == ("$x$", "$u$", "$k$")
    lines = _lines(ax_x)
    assert len(lines) == 3
    for line, N in zip(lines, [3, 6, 9], strict=True):
        np.testing.assert_array_equal(line.get_ydata(), sw[N].state_mean[:, 0])
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend == ["N = 3", "N = 6", "N = 9"]
    # drawn into a given figure
    given = Figure()
    assert plotting.horizon_trajectories(sw.moments, ["u"], fig=given) is given
    assert len(given.axes) == 1


def test_sample_trajectories_one_panel_per_horizon_and_variable(scalar_sweep):
    S = paper.sample_frame(scalar_sweep, n=16, seed=3)
    fig = plotting.sample_trajectories(S)
    assert len(fig.axes) == 2 * 3
    ax = fig.axes[2]  # x, N = 24
    assert ax.get_title() == "N = 24"
    lines = _lines(ax)
    assert len(lines) == 16 + 1  # the realisations and their mean
    wide = S[(S["N"] == 24) & (S["variable"] == "x")].pivot(index="k", columns="sample", values="value")
    np.testing.assert_allclose(np.column_stack([ln.get_ydata() for ln in lines[:16]]), wide.to_numpy())
    np.testing.assert_allclose(lines[16].get_ydata(), wide.mean(axis=1))
    assert [a.get_ylabel() for a in fig.axes if a.get_ylabel()] == ["$x$", "$u$"]


def test_sample_frame_reproducible_per_horizon(scalar_sweep):
    a = paper.sample_frame(scalar_sweep, n=4, seed=9)
    b = paper.sample_frame({24: scalar_sweep[24]}, n=4, seed=9)
    pd.testing.assert_frame_equal(a[a["N"] == 24].reset_index(drop=True), b)
    with pytest.raises(st.ProblemError, match="source"):
        paper.sample_frame([1, 2])


def test_coefficient_trajectories_labels(scalar_sweep):
    fig = plotting.coefficient_trajectories(paper.aggregated_coefficients(scalar_sweep))
    labels = [a.get_ylabel() for a in fig.axes]
    assert labels == ["$x_{0}(k)$", "$x_{1}(k)$", r"$x^{w}_{\Sigma}(k)$",
                      "$u_{0}(k)$", "$u_{1}(k)$", r"$u^{w}_{\Sigma}(k)$"]
    assert len(_lines(fig.axes[0])) == 3


def test_moment_trajectories_with_stationary_lines(cstr_sweep):
    M = cstr_sweep.moments
    stat = pd.DataFrame({"variable": ["xA", "xB", "u"], "mean": [0.1, -0.1, 4.9], "variance": [0.008, 0.017, 0.0]})
    fig = plotting.moment_trajectories(M, stationary=stat)
    assert len(fig.axes) == 6
    ax_mean_xb, ax_var_xa = fig.axes[1], fig.axes[3]
    assert ax_mean_xb.get_ylabel() == r"$\mathbb{E}[x_{B}]$" and ax_var_xa.get_ylabel() == r"$\mathbb{V}[x_{A}]$"
    dashed = [ln for ln in ax_mean_xb.get_lines() if ln.get_linestyle() == "--"]
    assert len(dashed) == 1 and dashed[0].get_ydata()[0] == -0.1
    np.testing.assert_allclose(_lines(ax_var_xa)[1].get_ydata(), cstr_sweep[20].state_variance[:, 0])
    # the input variance is zero up to round-off: drawn as an exact zero line
    assert all(np.all(ln.get_ydata() == 0) for ln in _lines(fig.axes[5]) if ln.get_linestyle() == "-")
    with pytest.raises(st.ProblemError, match="stationary: no moments"):
        plotting.moment_trajectories(M, stationary=stat.iloc[:1])


def test_pdf_histogram_and_ridges():
    rng = np.random.default_rng(0)
    samples = pd.DataFrame({"sample": np.tile(np.arange(2000), 3), "k": np.repeat([0, 5, 10], 2000),
                            "variable": "x", "value": rng.normal(size=6000) * np.repeat([0.5, 1, 1], 2000)})
    x = np.linspace(-4, 4, 201)
    pdfs = pd.concat([pd.DataFrame({"k": k, "variable": "x", "x": x,
                                    "density": np.exp(-x ** 2 / (2 * s ** 2)) / (s * np.sqrt(2 * np.pi))})
                      for k, s in [(0, 0.5), (5, 1), (10, 1)]])
    ax = plotting.pdf_histogram(samples, pdfs[pdfs["k"] == 5], "x", k=5)
    assert isinstance(ax, Axes) and ax.get_xlabel() == "$x$" and ax.get_ylabel() == "density"
    heights = [p.get_height() for p in ax.patches]
    assert len(heights) == 60
    assert sum(heights) * (ax.patches[0].get_width()) == pytest.approx(1.0)  # a density histogram
    fig = plotting.pdf_ridges(samples, pdfs, ["x"], title="$N = 10$")
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == ["$k = 0$", "$k = 5$", "$k = 10$"]
    assert fig.axes[0].get_title() == "$x$, $N = 10$"
    with pytest.raises(st.ProblemError, match="k: the samples hold several steps"):
        plotting.pdf_histogram(samples, pdfs, "x")
    with pytest.raises(st.ProblemError, match="steps"):
        plotting.pdf_ridges(samples, pdfs, ["x"], steps=[0, 7])
    with pytest.raises(st.ProblemError, match="variable"):
        plotting.pdf_histogram(samples, pdfs, "y", k=0)


def test_fixed_noise_figure_draws_one_noise_realisation(cstr_sweep):
    P = st.examples.cstr()
    F = st.fixed_noise_experiment(P, [10, 20], 3, seed=4, solutions=cstr_sweep.solutions)
    # recover w(k) = x(k+1) - A x(k) - B u(k) from every trajectory: one and the same sequence
    noises = []
    for _, g in F.groupby(["N", "run"]):
        wide = g.pivot(index="k", columns="variable", values="value")
        x, u = wide[["xA", "xB"]].to_numpy(), wide["u"].to_numpy()[:-1, None]
        noises.append(x[1:] - x[:-1] @ P.A.T - u @ P.B.T)
    for w in noises:
        np.testing.assert_allclose(w, noises[-1][: len(w)], atol=1e-12)
        assert np.all(np.abs(w) <= 0.1)  # the uniform noise's support
    x0 = F[F["k"] == 0].pivot_table(index="run", columns="variable", values="value")
    assert x0["xA"].nunique() == 3
    fig = plotting.fixed_noise(F)
    assert len(fig.axes) == 3 and len(_lines(fig.axes[0])) == 6
    with pytest.raises(st.ProblemError, match="unknown variable"):
        plotting.fixed_noise(F, ["xC"])


def test_turnpike_plots():
    d = pd.DataFrame({"N": np.repeat([10, 20], [11, 21]),
                      "k": np.r_[np.arange(11), np.arange(21)],
                      "distance": np.r_[0.5 ** np.minimum(np.arange(11), 10 - np.arange(11)),
                                        0.5 ** np.minimum(np.arange(21), 20 - np.arange(21))]})
    ax = plotting.turnpike_distance(d, eps=0.05)
    assert ax.get_yscale() == "log" and ax.get_xlabel() == "$k$"
    assert len(_lines(ax)) == 3
    counts = pd.DataFrame({"N": [10, 20, 10, 20], "count": [7, 7, 3, 3], "example": ["a", "a", "b", "b"]})
    ax = plotting.turnpike_count(counts, hue="example")
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["a", "b"]
    np.testing.assert_array_equal(_lines(ax)[1].get_ydata(), [3, 3])
    with pytest.raises(st.ProblemError, match="eps"):
        plotting.turnpike_distance(d, eps=0)
    with pytest.raises(st.ProblemError, match="hue"):
        plotting.turnpike_count(counts, hue="gamma")


@pytest.mark.parametrize("call", [
    lambda M, S: plotting.horizon_trajectories(M, ["y"]),
    lambda M, S: plotting.sample_trajectories(S, ["y"]),
    lambda M, S: plotting.moment_trajectories(M, "nope"),
    lambda M, S: plotting.fixed_noise(S.assign(N=3), ["y"]),
])
def test_unknown_variable_is_a_problem_error(call, scalar_sweep):
    S = paper.sample_frame(scalar_sweep, n=2)
    with pytest.raises(st.ProblemError, match="unknown variable"):
        call(scalar_sweep.moments, S)


def test_bad_frames_and_targets(scalar_sweep):
    with pytest.raises(st.ProblemError, match="frame: expected a pandas DataFrame"):
        plotting.horizon_trajectories([1, 2, 3])
    with pytest.raises(st.ProblemError, match=r"missing \['variance'\]"):
        plotting.moment_trajectories(scalar_sweep.moments.drop(columns="variance"))
    with pytest.raises(st.ProblemError, match="empty"):
        plotting.horizon_trajectories(scalar_sweep.moments.iloc[:0])
    with pytest.raises(st.ProblemError, match="fig: expected a matplotlib Figure"):
        plotting.horizon_trajectories(scalar_sweep.moments, fig="figure")
    with pytest.raises(st.ProblemError, match="ax: expected a matplotlib Axes"):
        plotting.turnpike_count(pd.DataFrame({"N": [1], "count": [0]}), ax=Figure())
    with pytest.raises(st.ProblemError, match="n: expected"):
        plotting.sample_trajectories(paper.sample_frame(scalar_sweep, n=2), n=0)


def test_figure_saves_as_png_of_the_stated_size(tmp_path, scalar_sweep):
    fig = plotting.sample_trajectories(paper.sample_frame(scalar_sweep, n=16))
    path = tmp_path / "samples.png"
    fig.savefig(path, dpi=100)
    image = matplotlib.image.imread(path)
    w, h = fig.get_size_inches()
    assert image.shape[:2] == (round(h * 100), round(w * 100))
    assert image[..., :3].std() > 0.05  # not blank


# -- the convention: one panel → ax=None and the Axes; several panels → fig=None and the figure -------------
ONE_PANEL = ["pdf_histogram", "turnpike_distance", "turnpike_count", "dissipation"]
SEVERAL_PANELS = ["horizon_trajectories", "sample_trajectories", "coefficient_trajectories",
                  "moment_trajectories", "pdf_ridges", "fixed_noise", "closed_loop_trajectories"]


def test_every_drawing_function_follows_the_convention_of_the_module_docstring():
    import inspect

    drawing = [name for name in plotting.__all__ if name not in ("symbol", "aggregate_noise")]
    assert sorted(drawing) == sorted(ONE_PANEL + SEVERAL_PANELS)
    one, several = plotting.__doc__.split("* **Several panels**")
    for names, target, other, returns, text in ((ONE_PANEL, "ax", "fig", "Axes", one),
                                                (SEVERAL_PANELS, "fig", "ax", "Figure | SubFigure", several)):
        for name in names:
            sig = inspect.signature(getattr(plotting, name))
            param = sig.parameters[target]
            assert param.kind is param.KEYWORD_ONLY and param.default is None, name
            assert other not in sig.parameters, name
            assert sig.return_annotation == returns, name
            assert f":func:`{name}`" in text, f"{name} is not listed with its kind in the module docstring"


@pytest.fixture(scope="module")
def drawings(scalar_sweep):
    """Each drawing function with arguments, by name."""
    S = paper.sample_frame(scalar_sweep, n=4, seed=0)
    rng = np.random.default_rng(1)
    samples = pd.DataFrame({"sample": np.tile(np.arange(200), 2), "k": np.repeat([0, 5], 200), "variable": "x",
                            "value": rng.normal(size=400)})
    x = np.linspace(-4, 4, 41)
    pdfs = pd.concat([pd.DataFrame({"k": k, "variable": "x", "x": x, "density": np.exp(-x ** 2 / 2) / 2.5})
                      for k in (0, 5)])
    d = pd.DataFrame({"N": 6, "k": range(7), "distance": [2.0 ** -min(k, 6 - k) for k in range(7)]})
    p = st.examples.cstr()
    return {
        "horizon_trajectories": (scalar_sweep.moments,),
        "sample_trajectories": (S,),
        "coefficient_trajectories": (paper.aggregated_coefficients(scalar_sweep),),
        "moment_trajectories": (scalar_sweep.moments,),
        "pdf_ridges": (samples, pdfs),
        "fixed_noise": (S[S["sample"] == 0].drop(columns="sample"),),  # one realisation per horizon
        "pdf_histogram": (samples, pdfs[pdfs["k"] == 0], "x"),
        "turnpike_distance": (d,),
        "turnpike_count": (pd.DataFrame({"N": [6, 12], "count": [2, 2]}),),
        "dissipation": (st.dissipativity(p), st.solve(p, 10)),
        "closed_loop_trajectories": (st.mpc(p, 8, 6, runs=6, seed=0, progress=False),),
    }


@pytest.mark.parametrize("name", ONE_PANEL)
def test_a_one_panel_function_returns_the_axes_it_drew_into(name, drawings):
    args = drawings[name]
    kwargs = {"k": 0} if name == "pdf_histogram" else {}
    ax = getattr(plotting, name)(*args, **kwargs)
    assert isinstance(ax, Axes) and isinstance(ax.figure, Figure) and ax.figure.axes == [ax]
    assert ax.get_lines() or ax.patches
    fig = Figure()
    left, right = fig.subplots(1, 2)
    assert getattr(plotting, name)(*args, **kwargs, ax=right) is right
    assert (right.get_lines() or right.patches) and not left.get_lines() and fig.axes == [left, right]
    with pytest.raises(st.ProblemError, match="ax: expected a matplotlib Axes"):
        getattr(plotting, name)(*args, **kwargs, ax=fig)


@pytest.mark.parametrize("name", SEVERAL_PANELS)
def test_a_several_panel_function_returns_the_figure_it_drew_into(name, drawings):
    args = drawings[name]
    fig = getattr(plotting, name)(*args)
    assert isinstance(fig, Figure) and fig.axes and all(ax.get_lines() or ax.patches for ax in fig.axes)
    n = len(fig.axes)
    # into a given figure, with or without a layout engine, and into a subfigure of a larger one
    plain = Figure()
    assert getattr(plotting, name)(*args, fig=plain) is plain and len(plain.axes) == n
    outer = Figure(figsize=(7, 6), layout="constrained")
    top, bottom = outer.subfigures(2, 1)
    bottom.add_subplot().plot([0, 1], [0, 1])
    assert getattr(plotting, name)(*args, fig=top) is top
    assert len(top.axes) == n and len(outer.axes) == n + 1 and top.legends
    outer.draw_without_rendering()  # lays out
    with pytest.raises(st.ProblemError, match="fig: expected a matplotlib Figure"):
        getattr(plotting, name)(*args, fig=plain.axes[0])


def test_the_return_type_does_not_depend_on_the_number_of_panels(scalar_sweep):
    fig = plotting.horizon_trajectories(scalar_sweep.moments, ["x"])  # one variable, one panel
    assert isinstance(fig, Figure) and len(fig.axes) == 1
