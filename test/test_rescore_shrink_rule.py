"""bench/rescore_shrink_rule.py reads the verdict's own reason: it must find the candidate
that ``scoring.verdict`` reports as a partial fit, and only that kind of verdict."""

import importlib.util
from pathlib import Path

import pytest

from gt_twin.gap import scoring
from gt_twin.gap.scoring import ChannelScore, Score

SPEC = importlib.util.spec_from_file_location(
    "rescore_shrink_rule", Path(__file__).resolve().parents[1] / "bench" / "rescore_shrink_rule.py")
RS = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(RS)


def _score(label: str, shrinkage: float) -> Score:
    ch = {"T7": ChannelScore(rms_before=5e-3, rms_after=2e-3, noise=1e-3, shrinkage_raw=0.6,
                             shrinkage=shrinkage)}
    return Score(label=label, effect=label.split("[")[0], params={"x": 1.0}, options={},
                 n_params=1, S_train=100.0, S_test=100.0, bic=-200.0, dbic=-50.0,
                 lr_train=80.0, p_train=1e-18, lr_null=None, shrinkage=shrinkage,
                 shrinkage_raw=0.6, material=3.0, channels=ch, n_test=1000)


def test_finds_the_partial_fit_that_verdict_reports(monkeypatch):
    monkeypatch.setattr(scoring, "within_noise", lambda tests, alpha=scoring.ALPHA: False)
    best = _score("turbine_erosion[step]", 0.82)
    v, reason, chosen = scoring.verdict([best, _score("sensor_bias[T7,const]", 0.8)], {},
                                        lambda s: {})
    assert v == "unexplained" and chosen is None  # 0.82 < SHRINK_HIGH = 0.9
    ranking = [{"label": "sensor_bias[T7,const]", "effect": "sensor_bias", "shrinkage": 0.8},
               {"label": best.label, "effect": best.effect, "shrinkage": 0.82}]
    hit = RS.partial_best({"verdict": v, "reason": reason, "ranking": ranking})
    assert hit is not None and hit["label"] == "turbine_erosion[step]"
    # a named effect, or unexplained for another reason, is not re-decided
    assert RS.partial_best({"verdict": "turbine_erosion", "reason": reason}) is None
    assert RS.partial_best({"verdict": "unexplained", "reason": "residuals of T7 are not "
                            "noise, and no candidate is significant"}) is None
    with pytest.raises(SystemExit, match="not in its ranking"):
        RS.partial_best({"verdict": v, "reason": reason, "ranking": ranking[:1]})
