import pytest
import torch

from dfnet.evaluation.metrics import summarize_errors, threshold_key
from dfnet.geometry import error_medians


def test_summary_hand_computed():
    s = summarize_errors([0.01, 0.04, 0.2, 1.0], [1.0, 6.0, 3.0, 20.0])
    assert s["median_t_m"] == pytest.approx(0.12) and s["median_r_deg"] == pytest.approx(4.5)
    assert s["mean_t_m"] == pytest.approx(0.3125) and s["n"] == 4
    assert s["acc"] == {"2cm_2deg": 0.25, "5cm_5deg": 0.25, "10cm_10deg": 0.5}
    out = summarize_errors([0.3], [1.0], outdoor=True)["acc"]
    assert out["0.5m_5deg"] == 1.0 and out["0.25m_2deg"] == 0.0 and out["5m_10deg"] == 1.0


def test_threshold_keys():
    assert threshold_key(0.05, 5) == "5cm_5deg" and threshold_key(5.0, 10) == "5m_10deg"


def test_medians_of_tensors_average_the_two_middle_values():
    # torch.median would give the lower middle values, 0.04 m and 3 deg
    t, r = torch.tensor([1.0, 0.01, 0.2, 0.04]), torch.tensor([20.0, 1.0, 3.0, 6.0])
    assert error_medians(t, r) == pytest.approx((0.12, 4.5))
    assert error_medians([0.3, 0.1, 0.2], [3.0, 1.0, 2.0]) == pytest.approx((0.2, 2.0))
