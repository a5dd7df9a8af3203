"""The sensor layer: sensor descriptions, the IMU's readings from the kinematics, and the
simulated encoders and IMU of the C loop against their definitions (quantization, noise
density by its spectrum, bias, bias random walk, full scale, resolution)."""
import dataclasses
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.signal import welch

from mkrobot.model import MKModel
from mkrobot.model.mechanics import DerivedModel, load_robot
from mkrobot.sensors.description import (Accelerometer, Encoders, Gyro, SensorDescription,
                                         SensorError, load_sensors, sensors_from_mapping)
from mkrobot.sensors.imu import body_swing, geometry_of, imu_function
from mkrobot.simulation.options import OptionError, SimulationOptions
from mkrobot.simulation.simulate import simulate

ROOT = Path(__file__).resolve().parent.parent
TYPICAL = load_sensors(ROOT / "examples" / "sensors" / "typical.toml")
RIGID = DerivedModel(load_robot(ROOT / "examples" / "robots" / "paper.toml"))
TS = 1e-3


def quiet(**changes) -> SensorDescription:
    """The typical sensors with no noise, no bias and no rounding (``changes`` to the gyro
    and accelerometer: ``gyro={...}``, ``acc={...}``)."""
    gyro = Gyro(**{"noise_density": 0.0, "bias": (0, 0, 0), **changes.get("gyro", {})})
    acc = Accelerometer(**{"noise_density": 0.0, "bias": (0, 0, 0),
                           "position": TYPICAL.accelerometer.position, **changes.get("acc", {})})
    return dataclasses.replace(TYPICAL, gyro=gyro, accelerometer=acc)


def run(sensors, model=MKModel(), t_end=5.0, **options):
    o = SimulationOptions(options.pop("trajectory", "wide_ellipse"), "robust", sample_time=TS,
                          sensors=sensors, t_end=t_end, **options)
    return simulate(o, model=model)


def ideal_readings(result) -> np.ndarray:
    """The IMU's readings of each row from Python: the IMU function at the plant's true state
    with its rate under the torque that acted before the sample (zero at the start)."""
    model = result.plant_model
    s, u = ca.SX.sym("s", 8), ca.SX.sym("u", 2)
    rates = ca.Function("f", [s, u], [model.dynamics(s, u)[5:8]])
    geometry = geometry_of(model, result.options.sensors.accelerometer.position)
    imu = imu_function()
    before = np.vstack([np.zeros((1, 2)), result.u[:-1]])
    return np.array([np.array(imu(x, rates(x, ub), geometry)).ravel()
                     for x, ub in zip(result.states, before)])


# --- descriptions ---------------------------------------------------------------------------

def test_examples_load_and_round_trip():
    ideal = load_sensors(ROOT / "examples" / "sensors" / "ideal.toml")
    assert ideal.ideal and not TYPICAL.ideal
    assert sensors_from_mapping(TYPICAL.as_dict()) == TYPICAL
    gyro_std, acc_std = TYPICAL.reading_std(TS)
    assert gyro_std == pytest.approx(2.4e-4 * math.sqrt(1000 / 2))
    assert acc_std == pytest.approx(1.5e-3 * math.sqrt(1000 / 2))


@pytest.mark.parametrize("text,fragment", [
    ("[encoders]\ncounts_per_turn = 0\n[gyro]\n[accelerometer]\n", "encoders.counts_per_turn"),
    ("[encoders]\ncounts_per_turn = 100\n", "gyro: missing"),
    ("[gyro]\nnoise_density = -1\n[encoders]\ncounts_per_turn = 1\n[accelerometer]\n",
     "gyro.noise_density"),
    ("[accelerometer]\nposition = [0, 0]\n[encoders]\ncounts_per_turn = 1\n[gyro]\n",
     "accelerometer.position"),
    ("[gyro]\nnoise = 1\n", "gyro.noise: unknown key"),
    ("colour = 1\n", "colour: unknown key"),
    ("sample_time = -1\n", "sample_time"),
])
def test_bad_sensor_files_are_refused_naming_the_key(tmp_path, text, fragment):
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(SensorError, match=fragment.replace("[", r"\[")):
        load_sensors(path)


def test_bad_sensor_file_through_the_command_line_is_one_line_exit_2(tmp_path):
    import subprocess
    import sys

    path = tmp_path / "s.toml"
    path.write_text("[gyro]\nnoise = 1\n")
    proc = subprocess.run([sys.executable, "-m", "mkrobot", "simulate", "--trajectory", "line",
                           "--law", "robust", "--sample-time", "0.001", "--sensors", str(path)],
                          capture_output=True, text=True, timeout=300)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "gyro.noise" in lines[0]


def test_sensors_need_a_sampled_controller_and_refuse_the_state_noise():
    with pytest.raises(OptionError, match="needs sample_time"):
        SimulationOptions("line", "robust", sensors=TYPICAL)
    with pytest.raises(OptionError, match="acts on the measured state"):
        SimulationOptions("line", "robust", sample_time=TS, sensors=TYPICAL,
                          conditions={"noise_std": (0, 0, 1e-3)})
    counted = SimulationOptions("line", "robust", sample_time=TS, sensors=TYPICAL,
                                conditions={"encoder_counts": 512})
    assert counted.sensors.encoders.counts_per_turn == 512
    assert counted.conditions.encoder_counts is None
    with pytest.raises(OptionError, match="needs backend c"):
        SimulationOptions("line", "robust", sample_time=TS, sensors=TYPICAL, backend="casadi")
    slow = dataclasses.replace(TYPICAL, gyro=dataclasses.replace(TYPICAL.gyro, rate=100.0))
    with pytest.raises(OptionError, match="gyro.rate"):
        SimulationOptions("line", "robust", sample_time=TS, sensors=slow)


def test_the_files_sample_time_and_delay_apply_and_a_different_one_is_refused():
    given = dataclasses.replace(TYPICAL, sample_time=0.002, delay_samples=2)
    o = SimulationOptions("line", "robust", sensors=given, predict_delay=True)
    assert o.sample_time == 0.002 and o.conditions.delay_samples == 2
    with pytest.raises(OptionError, match="the sensor description says"):
        SimulationOptions("line", "robust", sensors=given, sample_time=0.001)


# --- the IMU's readings ---------------------------------------------------------------------

@pytest.mark.parametrize("swing", [1, -1])
def test_imu_readings_against_hand_formulas_and_finite_differences(swing):
    """gyro = (-sin(sa) theta', s alpha', cos(sa) theta') by hand (the body frame turned by
    s alpha about the axle, then by theta); the accelerometer against the second finite
    difference of the sensor's position along the exact flow, plus gravity, in the body
    frame."""
    R, d, g = 0.254, 0.225, 9.81
    rng = np.random.default_rng(4)
    f = imu_function()
    for _ in range(5):
        s = np.r_[rng.uniform(-1, 1, 4), rng.uniform(-1, 1), rng.uniform(-0.5, 0.5, 3)]
        eta_dot, r = rng.uniform(-1, 1, 3), rng.uniform(-0.1, 0.1, 3)
        out = np.array(f(s, eta_dot, [R, d, g, swing, *r])).ravel()
        theta_dot, alpha_dot, a = (s[6] - s[5]) / d, s[7] / R, swing * s[4]
        assert np.allclose(out[:3], [-math.sin(a) * theta_dot, swing * alpha_dot,
                                     math.cos(a) * theta_dot], atol=1e-14)

        def pose(x):
            th = R / (2 * d) * (x[3] - x[2])
            Rz = np.array([[math.cos(th), -math.sin(th), 0], [math.sin(th), math.cos(th), 0],
                           [0, 0, 1]])
            b = swing * x[4]
            Ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
            return np.array([x[0], x[1], R]) + Rz @ Ry @ r, Rz @ Ry

        def rate(x):
            v = x[5] + x[6] + x[7]
            th = R / (2 * d) * (x[3] - x[2])
            return np.r_[v * math.cos(th), v * math.sin(th), 2 * x[5] / R, 2 * x[6] / R,
                         x[7] / R, eta_dot]

        def flow(x, t, n=200):
            h = t / n
            for _ in range(n):
                k1 = rate(x)
                k2 = rate(x + h / 2 * k1)
                k3 = rate(x + h / 2 * k2)
                k4 = rate(x + h * k3)
                x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            return x

        h = 1e-4
        p0, F = pose(s)
        acc = (pose(flow(s, h))[0] - 2 * p0 + pose(flow(s, -h))[0]) / h**2
        assert np.allclose(out[3:], F.T @ (acc + [0, 0, g]), atol=1e-6)


def test_at_rest_the_accelerometer_reads_gravity_in_the_body_frame():
    f = imu_function()
    for alpha in (0.0, 0.3, -0.7):
        s = np.array([0, 0, 0.4, 0.1, alpha, 0, 0, 0])
        out = np.array(f(s, np.zeros(3), [0.254, 0.225, 9.81, 1, 0.0, 0.0, -0.05])).ravel()
        assert np.allclose(out, [0, 0, 0, -9.81 * math.sin(alpha), 0, 9.81 * math.cos(alpha)],
                           atol=1e-14)


def test_the_printed_models_body_turns_by_minus_alpha():
    assert body_swing(MKModel()) == -1 and body_swing(RIGID) == 1


# --- the simulated sensors ------------------------------------------------------------------

@pytest.mark.parametrize("model", [MKModel(), RIGID], ids=["printed", "rigid"])
def test_quiet_sensors_read_the_kinematics_and_whole_counts(model):
    """Without noise, bias or rounding, the C loop's IMU readings are Python's at the
    plant's true state (to 1e-12), and the encoders read floor(phi N / 2 pi) exactly: each
    step of a count is one count."""
    result = run(quiet(), model)
    ideal = ideal_readings(result)
    raw = result.raw
    assert np.abs(raw[:, 2:] - ideal).max() <= 1e-12 * (1 + np.abs(ideal).max())
    counts = np.floor(result.states[:, 2:4] * TYPICAL.encoders.counts_per_turn / (2 * math.pi))
    assert np.array_equal(raw[:, :2], counts)
    assert np.isin(np.diff(raw[:, :2], axis=0), [-1.0, 0.0, 1.0]).all()
    assert np.abs(np.diff(raw[:, :2], axis=0)).sum() > 100    # the wheels do turn


def test_noise_has_its_density_in_a_flat_spectrum():
    """The gyro's and accelerometer's noise (reading - ideal) has the one-sided power spectral
    density density^2 across [0, rate/2] (Welch's estimate averaged over its bins, within
    4 %; its own spread is about 1 %), and the low and high halves of the band agree within
    10 %."""
    density = {"gyro": 3e-3, "acc": 2e-2}
    sensors = quiet(gyro={"noise_density": density["gyro"]},
                    acc={"noise_density": density["acc"]})
    result = run(sensors, t_end=20.0, conditions={"noise_seed": 11})
    noise = result.raw[:, 2:] - ideal_readings(result)
    for k in range(6):
        which = "gyro" if k < 3 else "acc"
        f, psd = welch(noise[:, k], fs=1 / TS, nperseg=256)
        band = psd[1:-1]
        assert band.mean() == pytest.approx(density[which] ** 2, rel=0.04), (k, band.mean())
        half = len(band) // 2
        assert band[:half].mean() / band[half:].mean() == pytest.approx(1.0, rel=0.1)


def test_bias_and_bias_random_walk():
    """A constant bias shifts the noise-free reading exactly; with a random walk alone, the
    reading's error moves by independent steps of standard deviation walk sqrt(ts) (their
    variance within 5 %, about 4 of its standard errors over 20000 steps)."""
    bias = (0.01, -0.02, 0.03)
    result = run(quiet(gyro={"bias": bias}, acc={"bias": (0.1, 0.2, -0.3)}))
    error = result.raw[:, 2:] - ideal_readings(result)
    assert np.allclose(error, [*bias, 0.1, 0.2, -0.3], atol=1e-12)
    walk = 0.05
    result = run(quiet(gyro={"bias_random_walk": walk}), t_end=20.0,
                 conditions={"noise_seed": 5})
    error = result.raw[:, 2:5] - ideal_readings(result)[:, :3]
    steps = np.diff(error, axis=0)
    assert steps.var(axis=0) == pytest.approx(np.full(3, walk**2 * TS), rel=0.05)
    assert abs(np.corrcoef(steps[:-1, 0], steps[1:, 0])[0, 1]) < 0.03


def test_full_scale_and_resolution():
    result = run(quiet(gyro={"full_scale": 0.05, "resolution": 1e-3},
                       acc={"resolution": 0.25}))
    gyro, acc = result.raw[:, 2:5], result.raw[:, 5:]
    ideal = ideal_readings(result)
    assert np.abs(gyro).max() == pytest.approx(0.05, abs=1e-12)
    assert np.abs(ideal[:, :3]).max() > 0.05                     # it did clip
    assert np.allclose(gyro / 1e-3, np.round(gyro / 1e-3), atol=1e-9)
    assert np.allclose(acc / 0.25, np.round(acc / 0.25), atol=1e-9)
    inside = np.abs(ideal[:, :3]) < 0.049
    assert np.abs(gyro - ideal[:, :3])[inside].max() <= 0.5e-3 + 1e-12


def test_the_ideal_description_is_the_state_measured():
    ideal = load_sensors(ROOT / "examples" / "sensors" / "ideal.toml")
    a = run(ideal, conditions={"noise_std": (1e-4, 1e-4, 1e-3), "noise_seed": 2})
    b = run(None, conditions={"noise_std": (1e-4, 1e-4, 1e-3), "noise_seed": 2})
    assert np.array_equal(a.states, b.states) and not a.raw.any()
