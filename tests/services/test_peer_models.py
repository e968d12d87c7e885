"""What the assist service makes legible motion for, from an observer version's params."""

import numpy as np

from services.peer_models import observer_theta


def test_a_posterior_sample_is_a_batch_and_a_mean_alone_is_one_theta():
    rows = np.column_stack([np.full((4, 8), 1 / 8), np.full(4, 9.0), np.full(4, 0.5)])
    batch = observer_theta({"sample": rows.tolist(), "weights": [1.0] + [0.0] * 7})
    assert batch.weights.shape == (4, 8) and batch.beta.shape == (4,)
    mean = observer_theta({"weights": [0.5, 0.3, 0.2], "beta": 10.0, "threshold": 0.4})
    assert mean.weights.shape == (3,) and float(mean.beta) == 10.0


def test_params_that_do_not_make_an_observer_are_refused():
    good = np.column_stack([np.full((2, 8), 1 / 8), np.full(2, 9.0), np.full(2, 0.5)])
    nan = good.copy()
    nan[0, 0] = np.nan
    for params in (
        {"sample": [1.0, 2.0, 3.0]},  # not rows
        {"sample": good[:, 1:].tolist()},  # seven weights
        {"sample": nan.tolist()},
        {"sample": "rows"},
        {"weights": [0.5, 0.5], "beta": 1.0, "threshold": 0.5},
        {"weights": [0.5, 0.3, 0.2], "beta": [1.0, 2.0], "threshold": 0.5},
        {"weights": [0.5, 0.3, 0.2], "beta": 1.0},
        {},
    ):
        assert observer_theta(params) is None, params
