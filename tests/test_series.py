import numpy as np

from rvops.series import true_runs


def test_true_runs_are_the_maximal_runs_of_flagged_epochs():
    flags = np.array([0, 1, 1, 0, 0, 1, 0, 1, 1, 1], bool)
    assert true_runs(flags) == [(1, 2), (5, 5), (7, 9)]
    assert true_runs(np.zeros(4, bool)) == []
    assert true_runs([True, False, True]) == [(0, 0), (2, 2)]
