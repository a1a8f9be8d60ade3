"""FLC: pyfuzzylite as the oracle on a dense (E, dE) grid, plus the incremental form."""
import fuzzylite as fl
import numpy as np
import pytest
from ddtrack.codegen.design import table_i_rules
from ddtrack.firmware.flc import FlcWheel, fuzzify
from ddtrack.firmware.params import FUZZY_TERMS, FlcParams


def params(e_max=2.0, de_max=1.5, out_max=0.3, resolution=100, incremental=False):
    return FlcParams(e_max=e_max, de_max=de_max, out_max=out_max, rules=table_i_rules(), resolution=resolution,
                     incremental=incremental, u_max=12.0)


def _variable(cls, name, half):
    h = half / 3
    terms = [fl.Ramp("NB", -half + h, -half)]
    for j, t in enumerate(FUZZY_TERMS[1:-1], start=1):
        c = -half + j * h
        terms.append(fl.Triangle(t, c - h, c, c + h))
    terms.append(fl.Ramp("PB", half - h, half))
    return cls(name=name, minimum=-half, maximum=half, lock_range=True, terms=terms)


def fuzzylite_engine(p):
    e = _variable(fl.InputVariable, "E", p.e_max)
    de = _variable(fl.InputVariable, "dE", p.de_max)
    u = _variable(fl.OutputVariable, "U", p.out_max)
    u.aggregation = fl.Maximum()
    u.defuzzifier = fl.Centroid(p.resolution)
    u.default_value = 0.0
    rules = [fl.Rule.create(f"if E is {FUZZY_TERMS[i]} and dE is {FUZZY_TERMS[j]} then U is {FUZZY_TERMS[p.rules[i][j]]}")
             for i in range(7) for j in range(7)]
    block = fl.RuleBlock(name="table1", conjunction=fl.Minimum(), implication=fl.Minimum(),
                         activation=fl.General(), rules=rules)
    eng = fl.Engine(name="flc", input_variables=[e, de], output_variables=[u], rule_blocks=[block])
    return eng


@pytest.mark.parametrize("p", [params(), params(e_max=0.7, de_max=3.0, out_max=5.0, resolution=37)])
def test_matches_pyfuzzylite_on_dense_grid(p):
    eng = fuzzylite_engine(p)
    wheel = FlcWheel(p)
    es, des = np.meshgrid(np.linspace(-1.2 * p.e_max, 1.2 * p.e_max, 61),
                          np.linspace(-1.2 * p.de_max, 1.2 * p.de_max, 61))
    # pyfuzzylite evaluates the whole grid at once.
    eng.input_variable("E").value = es.ravel()
    eng.input_variable("dE").value = des.ravel()
    eng.process()
    ref = np.asarray(eng.output_variable("U").value, dtype=float)
    ours = np.array([wheel.infer(float(e), float(de)) for e, de in zip(es.ravel(), des.ravel())])
    worst = float(np.max(np.abs(ours - ref)))
    assert worst < 1e-12 * p.out_max * 1e3


def test_fuzzify_partition_of_unity_and_shoulders():
    for x in np.linspace(-3, 3, 601):
        i, f = fuzzify(float(x), 2.0)
        assert 0 <= i <= 5 and 0.0 <= f <= 1.0
    assert fuzzify(-5.0, 2.0) == (0, 0.0)  # fully NB
    assert fuzzify(5.0, 2.0) == (5, 1.0)  # fully PB
    assert fuzzify(0.0, 2.0) == (3, 0.0)  # fully Z


def test_zero_inputs_give_zero():
    assert FlcWheel(params()).infer(0.0, 0.0) == pytest.approx(0.0, abs=1e-15)


def test_incremental_form_accumulates_and_saturates():
    p = FlcParams(e_max=2.0, de_max=2.0, out_max=0.5, rules=table_i_rules(), resolution=100, incremental=True,
                  u_max=1.0)
    w = FlcWheel(p)
    first = w.step(2.0)  # E = PB, dE = PB -> PB
    assert first > 0.3
    v = first
    for _ in range(10):
        v2 = w.step(2.0)  # E = PB, dE = Z -> PM: keeps increasing until the limit
        assert v2 >= v
        v = v2
    assert v == 1.0 and w.saturated
    w.reset()
    assert (w.u_prev, w.e_prev) == (0.0, 0.0)


def test_absolute_form_is_the_rule_surface():
    p = params()
    w = FlcWheel(p)
    assert w.step(1.0) == pytest.approx(w.infer(1.0, 1.0))
    assert w.step(1.5) == pytest.approx(w.infer(1.5, 0.5))
