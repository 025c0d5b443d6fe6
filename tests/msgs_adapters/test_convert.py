"""msgs_adapters.convert: the output messages' covariance layout, by the contract's words.

INTERFACE.md: /wind covariance rows/cols 0-2 = the wind error covariance (ENU, m^2/s^2), the
angular part unused with its diagonal -1; /air_data/velocity the same in FLU, while the estimator's
air-velocity columns are body FRD (y and z flip: the x-y and x-z covariances change sign).
"""

import numpy as np
import pytest

from msgs_adapters.convert import air_to_columns


def _air(n):
    rng = np.random.default_rng(n)
    keys = (
        'var_u',
        'var_v',
        'var_w',
        'cov_uv',
        'cov_uw',
        'cov_vw',
        'var_ua_x',
        'var_ua_y',
        'var_ua_z',
        'cov_ua_xy',
        'cov_ua_xz',
        'cov_ua_yz',
        'u',
        'v',
        'w',
        'tas',
        'alpha',
        'beta',
        'p_s',
        'q_c',
        'T_s',
        'ua_x',
        'ua_y',
        'ua_z',
    )
    air = {k: rng.normal(size=n) for k in keys}
    air['t_ns'] = np.arange(n, dtype=np.int64) * 10_000_000 + 1_700_000_000 * 10**9
    return air


@pytest.mark.parametrize('n', [1, 3])  # one live sample (list path) and a batch
def test_covariance_layout_follows_the_contract(n):
    air = _air(n)
    cols = air_to_columns(air, topics=['/wind', '/air_data/velocity'])
    assert set(cols) == {'/wind', '/air_data/velocity'}
    for i in range(n):
        g = lambda k: air[k][i]  # noqa: E731
        want = np.zeros((6, 6))
        want[:3, :3] = [
            [g('var_u'), g('cov_uv'), g('cov_uw')],
            [g('cov_uv'), g('var_v'), g('cov_vw')],
            [g('cov_uw'), g('cov_vw'), g('var_w')],
        ]
        want[3, 3] = want[4, 4] = want[5, 5] = -1.0
        got = np.asarray(cols['/wind']['twist.covariance'])[i].reshape(6, 6)
        np.testing.assert_array_equal(got, want)
        flu = np.zeros((6, 6))
        flu[:3, :3] = [
            [g('var_ua_x'), -g('cov_ua_xy'), -g('cov_ua_xz')],
            [-g('cov_ua_xy'), g('var_ua_y'), g('cov_ua_yz')],
            [-g('cov_ua_xz'), g('cov_ua_yz'), g('var_ua_z')],
        ]
        flu[3, 3] = flu[4, 4] = flu[5, 5] = -1.0
        got = np.asarray(cols['/air_data/velocity']['twist.covariance'])[i].reshape(6, 6)
        np.testing.assert_array_equal(got, flu)
        assert cols['/wind']['twist.twist.linear.x'][i] == g('u')
        assert cols['/air_data/velocity']['twist.twist.linear.y'][i] == -g('ua_y')  # FRD -> FLU


def test_without_an_estimate_the_wind_covariance_is_zero_unknown():
    air = _air(1)
    for k in ('var_u', 'var_v', 'var_w', 'cov_uv', 'cov_uw', 'cov_vw'):
        del air[k]
    cov = np.asarray(air_to_columns(air, topics=['/wind'])['/wind']['twist.covariance'])[0]
    assert (cov.reshape(6, 6)[:3, :3] == 0).all() and cov[21] == cov[28] == cov[35] == -1.0
