"""FLC universe grid search: ranks by the sum of EM and can tell a bad universe from a good one."""
from ddtrack.hil.studies import tune


def test_tune_ranks_points(cfg, monkeypatch):
    monkeypatch.setattr(tune, "GRID", {"e_max": (0.5,), "de_max": (0.5,)})
    monkeypatch.setitem(tune.OUT_GRID, "incremental", (0.001, 0.05))
    ranked = tune.tune(cfg, "incremental", jobs=2)
    assert [pt["out_max"] for _, pt in ranked] == [0.05, 0.001]  # 1 mV/step cannot follow the path
    assert ranked[0][0] < ranked[1][0]
