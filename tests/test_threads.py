import numpy as np
import pytest

from jaxskel import threads


@pytest.mark.parametrize("n, minimum", [(0, 4), (1, 4), (7, 4), (8, 4), (1000, 3), (5, 1)])
def test_ranges_cover_the_rows_in_order_each_at_least_the_minimum(n, minimum):
    ranges = threads.over_rows(lambda lo, hi: (lo, hi), n, minimum)
    assert ranges[0][0] == 0 and ranges[-1][1] == n
    assert all(a[1] == b[0] for a, b in zip(ranges[:-1], ranges[1:], strict=True))
    assert len(ranges) <= threads.WORKERS
    if len(ranges) > 1:
        assert min(hi - lo for lo, hi in ranges) >= minimum


def test_results_keep_the_order_of_their_ranges_and_errors_propagate():
    x = np.arange(10000.0)
    np.testing.assert_array_equal(np.concatenate(threads.over_rows(
        lambda lo, hi: x[lo:hi] * 2, len(x), 10)), x * 2)

    def fail(lo, hi):
        raise ValueError(f"rows {lo}:{hi}")

    with pytest.raises(ValueError, match="rows"):
        threads.over_rows(fail, 10000, 10)
