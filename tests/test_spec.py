"""Spec files: the issue's format, the paper's examples, and bad specs that name key and line."""

from pathlib import Path

import numpy as np
import pytest

import stochtp as st
from stochtp.spec import SpecError, grid_points, parse_spec, with_parameters

ROOT = Path(__file__).resolve().parents[1]

# The format of the issue, verbatim (comments included).
ISSUE_SPEC = """\
[system]
A = [[0.76, 0.0], [0.12, 0.88]]
B = [[0.005], [-0.005]]
E = [[1.0, 0.0], [0.0, 1.0]]     # optional, identity by default
states = ["xA", "xB"]
inputs = ["u"]
x0 = [{dist = "normal", mean = 0.5, std = 0.05}, {dist = "normal", mean = 0.8, std = 0.08}]
w  = [{dist = "uniform", low = -0.1, high = 0.1}, {dist = "uniform", low = -0.1, high = 0.1}]
[cost]                            # keys as in st.StochasticLQ: Q R S q r Qf qf
R = [[0.1]]
q = [1.0, 24.0]
r = [-0.5]
[[variance]]
state = "xA"
weight = 1e4
[[chance]]                        # state or input by name; lower/upper optional; rule optional
state = "xB"
upper = 0.5
prob = 0.9
[sweep]
horizons = [10, 20, 40, 80]
"""


def test_issue_format_builds_the_described_problem():
    spec = parse_spec(ISSUE_SPEC)
    # the same problem written directly in Python
    expected = st.examples.cstr_variance(1e4).replace(chance=[st.Chance(state="xB", upper=0.5, prob=0.9)])
    assert spec.problem.spec_hash() == expected.spec_hash()
    assert spec.horizons == [10, 20, 40, 80]
    assert spec.grid == {} and spec.points() == [{}]
    row = spec.problem.chance_rows[0]
    assert row.upper == 0.5 and row.lower is None
    assert row.tightening == pytest.approx((0.9 / 0.1) ** 0.5)  # one-sided Cantelli


@pytest.mark.parametrize("file, example", [("cstr.toml", st.examples.cstr_variance),
                                           ("scalar_chance.toml", st.examples.scalar_noise)])
def test_shipped_spec_files_are_the_papers_examples(file, example):
    spec = st.load_spec(ROOT / "examples" / file)
    assert spec.problem.spec_hash() == example().spec_hash()
    for params in spec.points():
        assert with_parameters(spec.problem, params).spec_hash() != spec.problem.spec_hash() or params in (
            {"gamma": 1e4}, {"prob": 0.8})


def test_cstr_spec_grid_gamma_zero_is_example_2():
    spec = st.load_spec(ROOT / "examples" / "cstr.toml")
    assert spec.grid == {"gamma": [0.0, 100.0, 10000.0]}
    p0 = with_parameters(spec.problem, {"gamma": 0.0})
    # a zero variance weight changes nothing in the fluctuation weights of Example 2
    for a, b in zip(p0.fluctuation_weights, st.examples.cstr().fluctuation_weights, strict=True):
        assert (a == b).all()


def _line_of(text: str, marker: str = "#<-") -> int:
    return next(i for i, line in enumerate(text.splitlines(), start=1) if marker in line)


def _edit(old: str, new: str) -> str:
    assert old in ISSUE_SPEC
    return ISSUE_SPEC.replace(old, new, 1)


BAD = {
    "unknown key in [system]": (_edit('inputs = ["u"]', 'inputs = ["u"]\nC = [[1.0]]  #<-'), "system.C", "unknown key"),
    "unknown key in [[chance]]": (_edit("prob = 0.9", "prob = 0.9\nprobability = 0.9  #<-"),
                                  "chance[0].probability", "unknown key"),
    "unknown section": (ISSUE_SPEC + "[solver]  #<-\ntol = 1e-8\n", "solver", "unknown section"),
    "A of the wrong shape": (_edit("A = [[0.76, 0.0], [0.12, 0.88]]", "A = [[0.76, 0.0, 1.0], [0.12, 0.88, 0.0]]  #<-"),
                             "system.A", "square"),
    "B of the wrong shape": (_edit("B = [[0.005], [-0.005]]", "B = [[0.005, 0.0, 1.0]]  #<-"), "system.B", "shape"),
    "q of the wrong length": (_edit("q = [1.0, 24.0]", "q = [1.0, 24.0, 3.0]  #<-"), "cost.q", "shape (2,)"),
    "x0 with one distribution too few": (
        _edit('x0 = [{dist = "normal", mean = 0.5, std = 0.05}, {dist = "normal", mean = 0.8, std = 0.08}]',
              'x0 = [{dist = "normal", mean = 0.5, std = 0.05}]  #<-'), "system.x0", "2 distributions"),
    "a string for a matrix entry": (_edit("R = [[0.1]]", 'R = [["0.1"]]  #<-'), "cost.R", "'0.1'"),
    "a string for a weight": (_edit("weight = 1e4", 'weight = "big"  #<-'), "variance[0].weight", "'big'"),
    "a string inside a distribution": (
        _edit('std = 0.08}]', 'std = "0.08"}]  #<-'), "system.x0[1].std", "'0.08'"),
    "a string for a horizon": (_edit("horizons = [10, 20, 40, 80]", 'horizons = [10, "20"]  #<-'),
                               "sweep.horizons", "positive integers"),
    "a horizon of zero": (_edit("horizons = [10, 20, 40, 80]", "horizons = [0, 10]  #<-"), "sweep.horizons",
                          "positive integers"),
    "prob out of (0, 1)": (_edit("prob = 0.9", "prob = 1.5  #<-"), "chance[0].prob", "(0, 1)"),
    "an unknown state name": (_edit('state = "xB"', 'state = "xC"  #<-'), "chance[0].state", "'xC'"),
    "an unknown distribution": (_edit('{dist = "uniform", low = -0.1, high = 0.1}]',
                                      '{dist = "cauchy", low = -0.1, high = 0.1}]  #<-'), "system.w[1].dist", "cauchy"),
    "a negative-definite R": (_edit("R = [[0.1]]", "R = [[-0.1]]  #<-"), "cost.R", "positive definite"),
    "a grid gamma of the wrong type": (_edit("horizons = [10, 20, 40, 80]", 'horizons = [10]\ngamma = ["a"]  #<-'),
                                       "sweep.gamma", "'a'"),
    "a grid prob out of range": (_edit("horizons = [10, 20, 40, 80]", "horizons = [10]\nprob = [0.5, 1.0]  #<-"),
                                 "sweep.prob", "(0, 1)"),
    "not TOML": (_edit("r = [-0.5]", "r = = [-0.5]  #<-"), "", "not valid TOML"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_spec_names_key_and_line(case):
    text, key, words = BAD[case]
    with pytest.raises(SpecError) as info:
        parse_spec(text, "bad.toml")
    err = info.value
    assert isinstance(err, st.ProblemError) and isinstance(err, ValueError)
    assert err.line == _line_of(text), str(err)
    assert str(err).startswith(f"bad.toml:{err.line}: ")
    assert err.key == key, str(err)
    assert words in str(err)


@pytest.mark.parametrize("section", ["system", "cost", "sweep"])
def test_missing_section_is_named(section):
    lines, out, skip = ISSUE_SPEC.splitlines(), [], False
    for line in lines:
        if line.startswith("["):
            skip = line.split("]")[0].strip("[") == section
        if not skip:
            out.append(line)
    with pytest.raises(SpecError, match=rf"missing section \[{section}\]"):
        parse_spec("\n".join(out))


def test_missing_required_key_is_named():
    text = _edit('w  = [{dist = "uniform", low = -0.1, high = 0.1}, {dist = "uniform", low = -0.1, high = 0.1}]', "")
    with pytest.raises(SpecError, match=r"system\.w: missing") as info:
        parse_spec(text)
    assert info.value.line == 1  # the [system] header


def test_gamma_grid_needs_a_variance_penalty():
    text = ISSUE_SPEC.replace("[[variance]]\nstate = \"xA\"\nweight = 1e4\n", "") + "gamma = [1.0]  #<-\n"
    with pytest.raises(SpecError, match="no variance penalty") as info:
        parse_spec(text)
    assert info.value.line == _line_of(text) and info.value.key == "sweep.gamma"


def test_load_spec_missing_file(tmp_path):
    with pytest.raises(SpecError, match="no such file"):
        st.load_spec(tmp_path / "nope.toml")


def test_spec_is_never_evaluated(tmp_path):
    path = tmp_path / "evil.toml"
    path.write_text(_edit("A = [[0.76, 0.0], [0.12, 0.88]]", 'A = "__import__(\'os\').getcwd()"  #<-'))
    with pytest.raises(SpecError, match="system.A"):
        st.load_spec(path)


def test_grid_helpers_bad_input():
    assert grid_points(None) == [{}]
    assert grid_points({"gamma": [0, 1], "prob": [0.8, 0.9]})[1] == {"gamma": 0, "prob": 0.9}
    with pytest.raises(st.ProblemError, match="grid\\['gamma'\\]"):
        grid_points({"gamma": []})
    with pytest.raises(st.ProblemError, match="distinct"):
        grid_points({"gamma": [1, 1]})
    with pytest.raises(st.ProblemError, match="horizon"):
        grid_points({"N": [1]})
    with pytest.raises(st.ProblemError, match="unknown parameter 'alpha'"):
        with_parameters(st.examples.cstr(), {"alpha": 1.0})
    with pytest.raises(st.ProblemError, match="no chance constraint"):
        with_parameters(st.examples.cstr(), {"prob": 0.9})


def test_every_distribution_kind_in_a_spec():
    text = """
[system]
A = [[0.5, 0.1], [0.0, 0.9]]
B = [1.0, 0.5]
E = [[1.0], [0.0]]
x0 = {dist = "mvnormal", mean = [1.0, 0.0], cov = [[0.04, 0.01], [0.01, 0.09]]}
w = [{dist = "chaos", family = "hermite", coefficients = [0.05, 0.05, 0.0707]}]
[cost]
Q = [[1.0, 0.0], [0.0, 2.0]]
R = 0.5
Qf = [[3.0, 0.0], [0.0, 3.0]]
[[chance]]
input = 0
lower = -4.0
prob = 0.7
rule = "gaussian"
[sweep]
horizons = [5]
prob = 0.75
"""
    spec = parse_spec(text)
    direct = st.StochasticLQ([[0.5, 0.1], [0.0, 0.9]], [1.0, 0.5], [[1.0], [0.0]],
                             x0=st.MultivariateNormal([1.0, 0.0], [[0.04, 0.01], [0.01, 0.09]]),
                             w=[st.Chaos("hermite", [0.05, 0.05, 0.0707])], Q=np.diag([1.0, 2.0]), R=0.5,
                             Qf=3 * np.eye(2), chance=[st.Chance(input=0, lower=-4.0, prob=0.7, rule="gaussian")])
    assert spec.problem.spec_hash() == direct.spec_hash()
    assert spec.grid == {"prob": [0.75]}
    for name, dist in (("beta", '{dist = "beta", a = 2.0, b = 3.0}'),
                       ("gamma", '{dist = "gamma", shape = 2.0, scale = 0.5}'),
                       ("deterministic", '{dist = "deterministic", value = 0.3}')):
        t = text.replace('x0 = {dist = "mvnormal", mean = [1.0, 0.0], cov = [[0.04, 0.01], [0.01, 0.09]]}',
                         f"x0 = [{dist}, {dist}]")
        assert parse_spec(t).problem.x0.mean[0] == pytest.approx(
            {"beta": 0.4, "gamma": 1.0, "deterministic": 0.3}[name])


# --- property: any problem written as a spec file reads back as the same problem --------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as hs  # noqa: E402

from stochtp.problem import problem_from_dict  # noqa: E402


def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v + '"'
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v))


_num = hs.floats(-3, 3, allow_nan=False).map(lambda x: round(x, 6))
_pos = hs.floats(0.05, 3).map(lambda x: round(x, 6))
_dist = hs.one_of(
    hs.builds(lambda m, s: {"dist": "normal", "mean": m, "std": s}, _num, _pos),
    hs.builds(lambda lo, w: {"dist": "uniform", "low": lo, "high": round(lo + w, 6)}, _num, _pos),
    hs.builds(lambda v: {"dist": "deterministic", "value": v}, _num),
)


@hs.composite
def _problems(draw):
    n, m = draw(hs.integers(1, 3)), draw(hs.integers(1, 2))
    mat = lambda r, c: [[draw(_num) for _ in range(c)] for _ in range(r)]  # noqa: E731
    system = {"A": mat(n, n), "B": mat(n, m), "states": [f"s{i}" for i in range(n)],
              "inputs": [f"in{j}" for j in range(m)], "x0": [draw(_dist) for _ in range(n)],
              "w": [draw(_dist) for _ in range(n)]}
    cost = {"R": [[draw(_pos) if i == j else 0.0 for j in range(m)] for i in range(m)],
            "q": [draw(_num) for _ in range(n)]}
    rows = {}
    if draw(hs.booleans()):
        rows["variance"] = [{"state": f"s{draw(hs.integers(0, n - 1))}", "weight": draw(_pos)}]
    if draw(hs.booleans()):
        rows["chance"] = [{"input": f"in{draw(hs.integers(0, m - 1))}", "upper": draw(_pos) + 5.0,
                           "prob": draw(hs.sampled_from([0.6, 0.8, 0.95]))}]
    return system, cost, rows


@settings(max_examples=40, deadline=None)
@given(_problems())
def test_spec_file_round_trip(drawn):
    system, cost, rows = drawn
    lines = ["[system]", *[f"{k} = {_toml_value(v)}" for k, v in system.items()],
             "[cost]", *[f"{k} = {_toml_value(v)}" for k, v in cost.items()]]
    for kind, items in rows.items():
        for row in items:
            lines += [f"[[{kind}]]", *[f"{k} = {_toml_value(v)}" for k, v in row.items()]]
    lines += ["[sweep]", "horizons = [3]"]
    spec = parse_spec("\n".join(lines))
    direct = problem_from_dict({**{k: v for k, v in system.items() if k not in ("states", "inputs")},
                                "state_names": system["states"], "input_names": system["inputs"], **cost, **rows})
    assert spec.problem.spec_hash() == direct.spec_hash()


def test_a_misspelt_method_is_refused_when_the_spec_loads(tmp_path):
    text = ISSUE_SPEC.replace("horizons = [10, 20, 40, 80]", 'horizons = [10, 20, 40, 80]\nmethod = "conicc"')
    path = tmp_path / "typo.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(SpecError) as info:
        st.load_spec(path)
    err = info.value
    assert err.key == "sweep.method" and err.line == text.splitlines().index('method = "conicc"') + 1
    for name in ("auto", "conic", "pce", "moment", "structured", "riccati"):
        assert repr(name) in str(err), name
    assert "did you mean 'conic'?" in str(err)


@pytest.mark.parametrize("method", ["auto", "conic", "pce", "moment", "structured", "riccati"])
def test_every_method_of_solve_loads_from_a_spec(method):
    spec = parse_spec(ISSUE_SPEC.replace("horizons = [10, 20, 40, 80]",
                                         f'horizons = [10, 20, 40, 80]\nmethod = "{method}"'))
    assert spec.method == method


def test_the_spec_layer_knows_the_methods_solve_runs():
    from stochtp.methods import METHODS
    from stochtp.settings import METHOD_NAMES

    assert sorted(METHOD_NAMES) == sorted(METHODS)
    guide = (ROOT / "docs" / "guide" / "spec-files.md").read_text(encoding="utf-8")
    row = next(line for line in guide.splitlines() if line.startswith("| `method` |"))
    assert all(f'"{name}"' in row for name in ("auto", *METHOD_NAMES))
