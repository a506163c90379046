"""The plant twin's sensors: white noise of the stated RMS, seeded, in sample order, and
the force measured as applied plus its own independent noise."""

import numpy as np

from vabh_core.signals import sensors

N = 200_000
# the sample RMS of N Gaussian samples is within 5/sqrt(2N) of its own relative to the
# true one, a sample autocorrelation or correlation of white samples within 5/sqrt(N) of 0
RMS_REL, CORR = 5 / np.sqrt(2 * N), 5 / np.sqrt(N)
LAGS = 50


def _plant(**kw):
    p = {"sensor_noise_m_s2": 0.02, "noise_seed": 7, "measure_force": True,
         "force_noise_n": 0.3}
    p.update(kw)
    return p


def _rms(x):
    return float(np.sqrt(np.mean(x**2)))


def _autocorrelation(x, lags):
    x = x - x.mean()
    return np.array([np.dot(x[:-k], x[k:]) for k in range(1, lags + 1)]) / np.dot(x, x)


def test_acceleration_noise_has_its_rms_and_is_white():
    e = sensors.acceleration_noise(_plant(), N)
    assert e is not None and len(e) == N
    assert abs(_rms(e) / 0.02 - 1) < RMS_REL
    assert abs(e.mean()) < CORR * 0.02
    assert np.max(np.abs(_autocorrelation(e, LAGS))) < CORR


def test_acceleration_noise_is_seeded_and_drawn_in_sample_order():
    e = sensors.acceleration_noise(_plant(), 4000)
    assert np.array_equal(e, sensors.acceleration_noise(_plant(), 4000))
    other = sensors.acceleration_noise(_plant(noise_seed=8), 4000)
    assert abs(np.corrcoef(e, other)[0, 1]) < 5 / np.sqrt(4000)
    # the plant node draws block by block from the same stream: the same samples
    rng = sensors.acceleration_rng(7)
    blocks = np.concatenate([rng.standard_normal(20) for _ in range(200)])
    assert np.array_equal(0.02 * blocks, e)
    assert np.array_equal(sensors.acceleration_noise(_plant(), 1000), e[:1000])


def test_no_acceleration_noise_is_none():
    assert sensors.acceleration_noise(_plant(sensor_noise_m_s2=0.0), N) is None


def test_measured_force_is_applied_plus_its_own_white_noise():
    applied = np.sin(2 * np.pi * 0.01 * np.arange(N))
    f = sensors.measured_force(_plant(), applied)
    noise = f - applied
    assert abs(_rms(noise) / 0.3 - 1) < RMS_REL
    assert np.max(np.abs(_autocorrelation(noise, LAGS))) < CORR
    # independent of the acceleration's noise of the same seed, and of what is applied
    e = sensors.acceleration_noise(_plant(), N)
    assert abs(np.corrcoef(noise, e)[0, 1]) < CORR
    assert np.allclose(sensors.measured_force(_plant(), np.zeros(N)), noise, rtol=0,
                       atol=1e-15)
    assert np.array_equal(sensors.measured_force(_plant(), applied), f)  # seeded


def test_measured_force_without_noise_is_the_applied_force_a_copy():
    applied = np.linspace(-1.0, 1.0, 101)
    f = sensors.measured_force(_plant(force_noise_n=0.0), applied)
    assert np.array_equal(f, applied) and f is not applied
    f[0] = 5.0
    assert applied[0] == -1.0


def test_no_force_measured_is_none():
    assert sensors.measured_force(_plant(measure_force=False), np.ones(10)) is None
