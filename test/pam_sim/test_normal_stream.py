"""The sensors' shared block of normal draws gives what one `Generator.normal` call per draw gave."""

from __future__ import annotations

import numpy as np

from pam_sim.sensors import NormalStream, Sensor, SensorConfig


def test_the_stream_gives_the_scalar_draws_of_the_generator_bit_for_bit() -> None:
    """Three noisy channels and a quantised one on one generator, drawn in turn across several blocks
    (3000 > 1024); the streamed sensors take `Sensor`'s undelayed fast paths, the scalar ones do not."""
    configs = [
        SensorConfig(noise_std=0.05),
        SensorConfig(noise_std=1e-6, resolution=1e-6),
        SensorConfig(noise_std=50.0),
        SensorConfig(resolution=0.01),
    ]
    generator, stream = np.random.default_rng(5), NormalStream(np.random.default_rng(5))
    scalar = [Sensor(c, generator) for c in configs]
    streamed = [Sensor(c, stream) for c in configs]
    values = np.linspace(-1.0, 1.0, 1000)
    one_by_one = [s.measure(float(v)) for v in values for s in scalar]
    blocked = [s.measure(float(v)) for v in values for s in streamed]
    assert one_by_one == blocked
    assert all(s.measure.__name__ == "measure" for s in scalar)  # the reference: Sensor.measure itself
    assert [s.measure.__name__ for s in streamed] == ["noisy", "noisy_quantised", "noisy", "quantised"]
    assert len(set(blocked[3::4])) == 201  # quantised to 0.01 over [-1, 1]
    assert len(set(blocked)) > 2900  # noise was drawn, not skipped


def test_the_stream_hands_out_each_draw_once() -> None:
    stream = NormalStream(np.random.default_rng(3))
    draws = [stream() for _ in range(2 * NormalStream.BLOCK + 5)]
    assert draws == np.random.default_rng(3).standard_normal(3 * NormalStream.BLOCK)[: len(draws)].tolist()


def test_take_gives_what_as_many_calls_give() -> None:
    """`take` (the compiled loop's noise) between single draws, across block ends: the same draws in order."""
    stream, reference = NormalStream(np.random.default_rng(9)), NormalStream(np.random.default_rng(9))
    taken: list[float] = [stream()]
    for count in (5, 1018, 1, 0, 3000, 7):  # 1 + 5 + 1018 ends the first block exactly
        taken += stream.take(count).tolist()
        taken.append(stream())
    assert taken == [reference() for _ in range(len(taken))]
    assert stream.take(0).shape == (0,) and len(set(taken)) == len(taken) == 4038
