import pytest

from dfnet.schedules import half_cosine


@pytest.mark.parametrize("final", [0.0, 0.01])
def test_half_cosine_falls_from_one_to_final_through_the_midpoint(final):
    assert half_cosine(0.0, final) == pytest.approx(1.0)
    assert half_cosine(0.5, final) == pytest.approx((1.0 + final) / 2)
    assert half_cosine(1.0, final) == pytest.approx(final)
    assert half_cosine(0.25, final) > half_cosine(0.75, final)
