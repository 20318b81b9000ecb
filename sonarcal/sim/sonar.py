"""The acoustic range sensor, in the spirit of ASSIM: a beam of rays, echoes, first detection.

Model (equations and defaults in docs/simulator.md):

* The transducer is a circular piston; its one-way directivity is ``D(θ) = 2 J1(x) / x`` with
  ``x = ka · sin θ``, and ``ka`` is set so that the main lobe's first nulls lie at
  ``± beam_width / 2``. ``rays`` rays spread evenly over the main lobe and ``side_lobes`` side
  lobes (out to the next null) sample the beam.
* Each ray's first hit gives an echo of amplitude
  ``D(θ)² · ρ · I(φ) · r^-p · 10^(-α (r - 1) / 10)`` relative to a perfect reflector at 1 m on
  axis (ρ reflection coefficient, φ incidence angle, p spreading exponent, α absorption per metre
  of the two-way path). Specular surfaces have ``I = max(0, 1 - (φ/φc)²)``: nothing beyond the
  critical angle φc; rough surfaces ``I = cos(φ)^q``.
* With ``corner_reflections`` a ray that met a specular surface and gave no direct echo is
  reflected once more; if the twice-reflected ray heads back to the transducer within φc (corners,
  retro-reflection, multipath) it returns an echo at half the three-leg path, with amplitude
  ``D(θ_tx) D(θ_rx) ρ1 ρ2 I(β) · spreading``.
* The first (nearest) echo at or above the threshold gives the range. The sensor converts time of
  flight with the speed of sound at its calibration temperature while the sound travels at the
  speed of the air's temperature, ``c(T) = 331.3 √(1 + T / 273.15)`` m/s; Gaussian noise of std
  ``noise_std + noise_std_per_m · r`` is added, the value is quantised, and REP 117 applies: no
  echo or beyond ``max_range`` is ``+inf``, below ``min_range`` is ``-inf``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import geometry
from .config import SonarConfig
from .world import World

FloatArray = NDArray[np.float64]

J1_ZEROS = (3.831705970207512, 7.015586669815619, 10.17346813506272, 13.32369193631422)
"""The first positive zeros of the Bessel function J1."""

_MAX_ELEMENTS = 2_000_000  # rays × segments per vectorised batch (memory bound)


def bessel_j1(x: FloatArray) -> FloatArray:
    """J1(x) from Bessel's integral ``(1/π) ∫₀^π cos(τ - x sin τ) dτ`` (trapezoid rule).

    The integrand is smooth and periodic, so 96 nodes give machine precision for |x| ≲ 40.
    """
    tau = np.linspace(0.0, math.pi, 97)
    weights = np.full(97, 1.0 / 96.0)
    weights[[0, -1]] = 0.5 / 96.0
    x = np.asarray(x, dtype=np.float64)
    values = np.cos(tau - x[..., None] * np.sin(tau))
    return np.asarray(values @ weights)


def piston_directivity(theta: FloatArray, ka: float) -> FloatArray:
    """One-way amplitude directivity ``2 J1(ka sin θ) / (ka sin θ)`` of a circular piston."""
    x = ka * np.sin(np.asarray(theta, dtype=np.float64))
    small = np.abs(x) < 1e-8
    safe = np.where(small, 1.0, x)
    return np.where(small, 1.0, 2.0 * bessel_j1(safe) / safe)


def speed_of_sound(temperature_c: float) -> float:
    """Speed of sound in dry air, m/s, at ``temperature_c`` °C: ``331.3 √(1 + T/273.15)``."""
    return 331.3 * math.sqrt(1.0 + temperature_c / 273.15)


@dataclass(frozen=True, eq=False)
class Beam:
    """The sampled beam of a :class:`SonarConfig` (computed once per configuration)."""

    ka: float
    angles: FloatArray  # (n,) ray angles relative to the boresight, rad
    one_way: FloatArray  # (n,) D(θ) at the rays
    table_angle: FloatArray  # (k,) |θ| from 0 to π/2, rad, for D at arbitrary angles
    table_one_way: FloatArray  # (k,)

    def directivity(self, theta: FloatArray) -> FloatArray:
        """D(θ) for any angles (interpolated from a fine table), rad."""
        a = np.abs((np.asarray(theta) + math.pi) % (2.0 * math.pi) - math.pi)
        out = np.interp(np.minimum(a, math.pi / 2.0), self.table_angle, self.table_one_way)
        return np.where(a > math.pi / 2.0, 0.0, out)  # nothing radiates backwards


@functools.lru_cache(maxsize=32)
def beam(cfg: SonarConfig) -> Beam:
    """The rays and directivity for ``cfg`` (cached: configurations are frozen)."""
    ka = J1_ZEROS[0] / math.sin(cfg.beam_width / 2.0)
    edge = J1_ZEROS[min(cfg.side_lobes, len(J1_ZEROS) - 1)]
    half = math.asin(edge / ka) if edge < ka else math.pi / 2.0
    angles = np.linspace(-half, half, cfg.rays)
    table_angle = np.linspace(0.0, math.pi / 2.0, 4097)
    return Beam(
        ka=ka,
        angles=angles,
        one_way=piston_directivity(angles, ka),
        table_angle=table_angle,
        table_one_way=piston_directivity(table_angle, ka),
    )


def _loss(r: FloatArray, cfg: SonarConfig) -> FloatArray:
    """Spreading and absorption relative to 1 m: ``r^-p · 10^(-α (r - 1) / 10)``."""
    with np.errstate(divide="ignore"):
        return np.asarray(
            r ** (-cfg.spreading_exponent) * 10.0 ** (-cfg.absorption_db_per_m * (r - 1.0) / 10.0)
        )


def _specular_factor(phi: FloatArray, cfg: SonarConfig) -> FloatArray:
    return np.maximum(1.0 - (phi / cfg.critical_angle) ** 2, 0.0)


def first_echoes(world: World, sensor_poses: FloatArray, cfg: SonarConfig) -> FloatArray:
    """True range of the first detectable echo for each sensor pose, before the sensor's errors.

    Args:
        world: the world.
        sensor_poses: (b, 3) x, y (m), yaw (rad) of the sonar in ``map``.
        cfg: the sonar configuration.

    Returns:
        (b,) metres along the (half) echo path, ``inf`` where no echo reaches the threshold.
    """
    poses = np.asarray(sensor_poses, dtype=np.float64).reshape(-1, 3)
    m = max(world.segments.shape[0], 1)
    n = cfg.rays
    step = max(1, _MAX_ELEMENTS // (n * m))
    out = np.empty(poses.shape[0])
    for i in range(0, poses.shape[0], step):  # batches of poses, only to bound memory
        out[i : i + step] = _first_echoes(world, poses[i : i + step], cfg)
    return out


def _first_echoes(world: World, poses: FloatArray, cfg: SonarConfig) -> FloatArray:
    b = beam(cfg)
    n, count = b.angles.size, poses.shape[0]
    seg = world.segments
    ex, ey = seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]
    seg_len = np.hypot(ex, ey)
    normals = np.stack([-ey / seg_len, ex / seg_len], axis=1)
    threshold = 10.0 ** (cfg.threshold_db / 20.0)

    heading = (poses[:, 2:3] + b.angles[None, :]).reshape(-1)
    d = np.stack([np.cos(heading), np.sin(heading)], axis=1)
    origin = np.repeat(poses[:, :2], n, axis=0)
    t1, j1 = geometry.first_hits(origin, d, seg)
    hit = j1 >= 0
    jj = np.where(hit, j1, 0)
    n1 = normals[jj]
    cos_inc = np.abs(np.einsum("ij,ij->i", d, n1))
    phi = np.arccos(np.minimum(cos_inc, 1.0))
    spec = world.specular[jj]
    incidence = np.where(spec, _specular_factor(phi, cfg), cos_inc**cfg.diffuse_exponent)
    gain = np.tile(b.one_way**2, count)
    with np.errstate(invalid="ignore"):
        amplitude = gain * world.reflection[jj] * incidence * _loss(t1, cfg)
    detected = hit & (amplitude >= threshold)
    ranges = np.where(detected, t1, np.inf)

    if cfg.corner_reflections:
        q = np.nonzero(hit & spec & ~detected)[0]
        if q.size:
            ranges[q] = _second_bounce(
                world,
                poses=poses,
                b=b,
                cfg=cfg,
                q=q,
                d=d,
                t1=t1,
                j1=j1,
                n1=n1,
                normals=normals,
                threshold=threshold,
            )
    return np.asarray(ranges.reshape(count, n).min(axis=1))


def _second_bounce(
    world: World,
    *,
    poses: FloatArray,
    b: Beam,
    cfg: SonarConfig,
    q: NDArray[np.intp],
    d: FloatArray,
    t1: FloatArray,
    j1: NDArray[np.int64],
    n1: FloatArray,
    normals: FloatArray,
    threshold: float,
) -> FloatArray:
    """Echo range (inf if none) of rays ``q`` after a second specular bounce back to the sensor."""
    n = b.angles.size
    pose = poses[q // n]
    d1, nrm = d[q], n1[q]
    p1 = pose[:, :2] + t1[q, None] * d1
    d2 = d1 - 2.0 * np.einsum("ij,ij->i", d1, nrm)[:, None] * nrm
    t2, j2 = geometry.first_hits(p1, d2, world.segments, exclude=j1[q])
    ok = (j2 >= 0) & world.specular[np.maximum(j2, 0)]
    k2 = np.maximum(j2, 0)
    n2 = normals[k2]
    p2 = p1 + np.where(ok, t2, 0.0)[:, None] * d2
    d3 = d2 - 2.0 * np.einsum("ij,ij->i", d2, n2)[:, None] * n2
    back = pose[:, :2] - p2
    leg3 = np.hypot(back[:, 0], back[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        cos_beta = np.einsum("ij,ij->i", d3, back) / leg3
        beta = np.arccos(np.clip(cos_beta, -1.0, 1.0))
        r_app = 0.5 * (t1[q] + t2 + leg3)
        rx = np.arctan2(-back[:, 1], -back[:, 0]) - pose[:, 2]
        amplitude = (
            b.one_way[q % n]
            * b.directivity(rx)
            * world.reflection[j1[q]]
            * world.reflection[k2]
            * _specular_factor(beta, cfg)
            * _loss(r_app, cfg)
        )
    detected = ok & (leg3 > 0.0) & (amplitude >= threshold)
    return np.where(detected, r_app, np.inf)


def measure(true_ranges: FloatArray, cfg: SonarConfig, *, rng: np.random.Generator) -> FloatArray:
    """What the sensor reports for first-echo ranges: speed of sound, noise, quantisation, limits.

    Args:
        true_ranges: (b,) metres, ``inf`` for no echo.
        cfg: the sonar configuration.
        rng: draws one standard normal per reading (also for no-echo readings).

    Returns:
        (b,) metres; ``+inf`` no echo within ``max_range``, ``-inf`` closer than ``min_range``.
    """
    r = np.asarray(true_ranges, dtype=np.float64)
    z = rng.standard_normal(r.shape)
    ratio = speed_of_sound(cfg.calibration_temperature_c) / speed_of_sound(cfg.air_temperature_c)
    finite = np.isfinite(r)
    rr = np.where(finite, r, 0.0)
    reading = rr * ratio + (cfg.noise_std + cfg.noise_std_per_m * rr) * z
    if cfg.quantisation > 0:
        reading = np.round(reading / cfg.quantisation) * cfg.quantisation
    reading = np.where(reading < cfg.min_range, -np.inf, reading)
    reading = np.where(reading > cfg.max_range, np.inf, reading)
    return np.where(finite, reading, np.inf)


def read_ranges(
    world: World, sensor_poses: FloatArray, cfg: SonarConfig, *, rng: np.random.Generator
) -> FloatArray:
    """(b,) readings in metres for (b, 3) sonar poses in ``map`` (the whole sensor model)."""
    return measure(first_echoes(world, sensor_poses, cfg), cfg, rng=rng)


def read_range(
    world: World, sensor_pose: FloatArray, cfg: SonarConfig, *, rng: np.random.Generator
) -> float:
    """One reading in metres for a (3,) sonar pose in ``map``; ``±inf`` as in :func:`measure`."""
    return float(read_ranges(world, np.asarray(sensor_pose).reshape(1, 3), cfg, rng=rng)[0])
