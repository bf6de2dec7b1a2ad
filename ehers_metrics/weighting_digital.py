"""Digital (second-order-section) versions of the ISO 2631-1 weightings, batch and streaming.

Each analog factor Hh, Hl, Ht, Hs of :mod:`ehers_metrics.weighting_analog` becomes one biquad. Designs:

``"matched"`` (default)
    Poles mapped exactly, z = exp(p T); the numerator is then chosen so that the section's magnitude
    equals the analog one at DC, at the Nyquist frequency and at the section's pole frequency
    (magnitude-matched biquad after M. Vicanek, "Matched Second Order Digital Filters", 2016; algebra
    in :func:`_matched_numerator`). Worst deviation from the analog weighting over 0.5..80 Hz:
    about -2.8 % (-0.25 dB) at fs = 500 Hz, -0.8 % at 1 kHz, -0.2 % at 2 kHz (see ``worst_deviation``).
    Phase: the analog phase advanced by about one sample (0.91 samples at 500 Hz), with < 0.7 degree of
    phase distortion left over 0.5..80 Hz at 500 Hz; a constant shift changes no r.m.s., VDV, MTVV or peak.
``"fitted"``
    For rates below 500 Hz, where the 100 Hz band-limit pole sits near or above the Nyquist frequency: the
    poles of the matched design (z = exp(p T)), the high-pass double zero kept at z = 1 (DC blocked exactly),
    and the numerator coefficients of the other sections fitted by least squares (Levenberg-Marquardt,
    started from the matched numerators) to the analog log-magnitude on 400 log-spaced frequencies of the
    weighting's nominal band up to :data:`BAND_TOP_FRACTION` x fs/2, and on 100 more from there to 0.98 fs/2
    with weight 0.2. Worst deviation over the band: docs/model.md section 3.6 (e.g. -1.74 % for Wd at
    200 Hz over 0.5..80 Hz, -1.01 % at 100 Hz over 0.5..40 Hz); above it, at most +14 %.
``"auto"`` (default)
    ``"matched"`` from 500 Hz, ``"fitted"`` below (:func:`design_for_rate`).
``"prewarped"``
    Bilinear transform with the numerator and the denominator of every section each pre-warped at its
    own characteristic frequency (exact there): about -5.8 % (-0.52 dB) at 80 Hz for fs = 500 Hz.
    Phase distortion of the bilinear designs: up to 3.7..4.7 degrees at 80 Hz for fs = 500 Hz.
``"bilinear"``
    Plain bilinear transform, s = 2 fs (z - 1)/(z + 1), kept for comparison: about -13.9 % (-1.3 dB)
    at 80 Hz for fs = 500 Hz; it leaves the ISO 8041-1 main-range band (+12 %/-11 %) above 74 Hz.

Supported sampling rates: 100 Hz .. 100 kHz (above 100 kHz the 0.08..0.4 Hz poles crowd z = 1 in double
precision). A record sampled at fs holds nothing above fs/2 (a logger's anti-alias filter starts below it),
so the band a weighting is verified over at fs is its nominal band (ISO 8041-1 Table 4: 0.5..80 Hz for the
whole-body weightings, 0.1..0.5 Hz for Wf) cut at :data:`BAND_TOP_FRACTION` x fs/2 (:func:`verified_band_hz`);
below 200 Hz that cuts the whole-body band, and :func:`check_nominal_band` refuses such a rate unless the
caller accepts the truncated band.

Start of a signal: the filter state is initialised to the steady state of a constant input equal to the
first sample (the signal is taken as constant before it starts), so a constant offset gives no step
transient. Weightings with a high-pass still need :func:`settling_time_s` to forget any other start.
Gravity: IMUs report specific force with +g on z (REP-145); subtract g before weighting. A constant
g is removed anyway, but a record whose first samples are off its steady level would turn it into a
large weighted step (peak, VDV, crest factor).
"""
from __future__ import annotations

import functools
import math

import numpy as np
from numpy.polynomial import polynomial as polynomial_ascending

from ehers_common.validation import ParameterError, check_choice, check_range
from ehers_metrics.weighting_analog import (
    AnalogSection,
    check_weighting_name,
    weighting_polynomials,
    weighting_response,
    weighting_sections,
)

MIN_SAMPLING_RATE_HZ = 100.0
MAX_SAMPLING_RATE_HZ = 100_000.0
DESIGNS = ("auto", "matched", "fitted", "prewarped", "bilinear")
DEFAULT_DESIGN = "auto"
#: "auto" uses the matched design from this rate up, the fitted one below, Hz.
MATCHED_FROM_HZ = 500.0
#: The top of the band a weighting is designed and verified over at fs: this fraction of fs/2.
BAND_TOP_FRACTION = 0.8
#: ISO 8041-1 Table 4 / ISO 2631-1 clauses 6 and 9: the nominal frequency band (Hz) of each weighting.
NOMINAL_BAND_HZ: dict[str, tuple[float, float]] = {
    "Wk": (0.5, 80.0), "Wd": (0.5, 80.0), "Wc": (0.5, 80.0), "We": (0.5, 80.0), "Wj": (0.5, 80.0),
    "Wf": (0.1, 0.5),
}
#: A verified band whose top is this close to the nominal top counts as covering it (a logger clock 1 % off).
NOMINAL_TOP_TOLERANCE = 0.01
_FIT_POINTS = 400
_ABOVE_BAND_WEIGHT = 0.2
#: A step's transient counts as settled once it stays below this fraction of the step (1 %).
SETTLING_FRACTION = 0.01


def check_sampling_rate(fs_hz: float) -> float:
    """Refuse sampling rates the digital weighting does not support."""
    return check_range("sampling rate fs_hz", fs_hz, MIN_SAMPLING_RATE_HZ, MAX_SAMPLING_RATE_HZ, unit="Hz")


def design_for_rate(fs_hz: float, design: str = DEFAULT_DESIGN) -> str:
    """The design ``design`` stands for at ``fs_hz``: "auto" is "matched" from 500 Hz and "fitted" below."""
    check_choice("design", design, DESIGNS)
    if design != "auto":
        return design
    return "matched" if check_sampling_rate(fs_hz) >= MATCHED_FROM_HZ else "fitted"


def verified_band_hz(name: str, fs_hz: float) -> tuple[float, float]:
    """The band over which the digital weighting is designed and verified at ``fs_hz``: the nominal band of
    ISO 8041-1 Table 4, its top cut at BAND_TOP_FRACTION x fs/2 (a sampled record holds nothing above fs/2)."""
    low, high = NOMINAL_BAND_HZ[check_weighting_name(name)]
    return low, min(high, BAND_TOP_FRACTION * check_sampling_rate(fs_hz) / 2.0)


def check_nominal_band(name: str, fs_hz: float, allow_truncated: bool = False) -> tuple[float, float]:
    """The verified band; refuses a rate whose verified band stops more than NOMINAL_TOP_TOLERANCE below the
    nominal top (unless allowed): below 198 Hz for the whole-body weightings."""
    band = verified_band_hz(name, fs_hz)
    nominal = NOMINAL_BAND_HZ[name]
    if band[1] < nominal[1] * (1.0 - NOMINAL_TOP_TOLERANCE) and not allow_truncated:
        needed_hz = 2.0 * nominal[1] * (1.0 - NOMINAL_TOP_TOLERANCE) / BAND_TOP_FRACTION
        raise ParameterError(
            f"sampling rate fs_hz = {fs_hz:g} Hz is too low for weighting {name} over its nominal band "
            f"{nominal[0]:g}..{nominal[1]:g} Hz (ISO 8041-1 Table 4): a record sampled at {fs_hz:g} Hz holds "
            f"nothing above fs/2 = {fs_hz / 2:g} Hz, so the ISO 8041-1 Table 5 tolerance cannot be met above "
            f"{band[1]:g} Hz ({BAND_TOP_FRACTION:g} x fs/2); allowed: fs_hz >= {needed_hz:g} Hz, or accept the "
            f"truncated band {band[0]:g}..{band[1]:g} Hz (--truncated-band)"
        )
    return band


def _magnitude_squared(section: AnalogSection, frequency_hz: float) -> float:
    s = 2j * math.pi * frequency_hz
    return abs(np.polyval(section.numerator, s) / np.polyval(section.denominator, s)) ** 2


def _matched_numerator(section: AnalogSection, poles_z: np.ndarray, fs_hz: float,
                       match_hz: float | None = None) -> np.ndarray:
    """Numerator b0 + b1 z^-1 + b2 z^-2 whose section magnitude matches the analog one at 0, fs/2 and f_pole.

    With phi1 = sin^2(w/2), phi0 = 1 - phi1, phi2 = 4 phi0 phi1, any quadratic c in z^-1 obeys
    |c(e^jw)|^2 = C0 phi0 + C1 phi1 + C2 phi2, C0 = (c0+c1+c2)^2, C1 = (c0-c1+c2)^2, C2 = -4 c0 c2.
    The three conditions |b|^2 = G |a|^2 (|a|^2 from the poles in product form, no cancellation near
    z = 1) are linear in B0, B1, B2; b follows from
    b0 + b2 = (sqrt B0 + sqrt B1)/2, b1 = (sqrt B0 - sqrt B1)/2, b0 b2 = -B2/4.
    """
    z1, z2 = poles_z
    a_dc = abs((1 - z1) * (1 - z2)) ** 2  # A0, written as products to avoid cancellation near z = 1
    a_nyquist = abs((1 + z1) * (1 + z2)) ** 2  # A1
    match_hz = section.denominator_hz if match_hz is None else match_hz
    phi1 = math.sin(math.pi * match_hz / fs_hz) ** 2
    phi0 = 1.0 - phi1
    phi2 = 4.0 * phi0 * phi1
    b_dc = _magnitude_squared(section, 0.0) * a_dc
    b_nyquist = _magnitude_squared(section, fs_hz / 2.0) * a_nyquist
    on_circle = np.exp(-2j * math.pi * match_hz / fs_hz)
    target = _magnitude_squared(section, match_hz) * abs((1 - z1 * on_circle) * (1 - z2 * on_circle)) ** 2
    b_cross = (target - b_dc * phi0 - b_nyquist * phi1) / phi2
    root_dc, root_nyquist = math.sqrt(b_dc), math.sqrt(b_nyquist)
    sum_outer = (root_dc + root_nyquist) / 2.0
    discriminant = sum_outer * sum_outer + b_cross
    if discriminant < -1e-12 * sum_outer * sum_outer:  # pragma: no cover - not met by the ISO weightings
        raise ParameterError(f"section {section.label}: no real matched numerator at fs_hz = {fs_hz!r} Hz")
    b0 = (sum_outer + math.sqrt(max(discriminant, 0.0))) / 2.0
    return np.array([b0, (root_dc - root_nyquist) / 2.0, sum_outer - b0])


def _matched_section(section: AnalogSection, fs_hz: float) -> np.ndarray:
    poles_z = np.exp(np.roots(section.denominator) / fs_hz)
    denominator = np.array([1.0, -float(np.real(poles_z.sum())), float(np.real(poles_z.prod()))])
    return np.concatenate([_matched_numerator(section, poles_z, fs_hz), denominator])


def _fitted_sections(name: str, fs_hz: float) -> np.ndarray:
    """The "fitted" design (module docstring): matched poles, high-pass zeros at z = 1, numerators fitted to
    the analog log-magnitude over the verified band. Deterministic (fixed grid, start and solver)."""
    sections = weighting_sections(name)
    low_hz, top_hz = verified_band_hz(name, fs_hz)
    denominators, start = [], []
    for section in sections:
        poles_z = np.exp(np.roots(section.denominator) / fs_hz)
        denominators.append(np.array([1.0, -float(np.real(poles_z.sum())), float(np.real(poles_z.prod()))]))
        # a pole frequency near or past Nyquist: match the start at half the band top instead
        start.append(_matched_numerator(section, poles_z, fs_hz, min(section.denominator_hz, top_hz / 2.0)))
    # above the band, up to 0.98 fs/2, with a small weight: keeps the response near the analog one there
    above_hz = np.geomspace(top_hz, 0.98 * fs_hz / 2.0, _FIT_POINTS // 4)[1:] if top_hz < 0.98 * fs_hz / 2.0 else []
    frequency = np.concatenate([np.geomspace(low_hz, top_hz, _FIT_POINTS), above_hz])
    weight = np.where(frequency > top_hz, _ABOVE_BAND_WEIGHT, 1.0)
    target = np.log(np.abs(weighting_response(name, frequency)))
    z_inverse = np.exp(-2j * math.pi * frequency / fs_hz)
    denominator_response = np.prod([np.polyval(a[::-1], z_inverse) for a in denominators], axis=0)
    high_pass_zeros = (1.0 - z_inverse) ** 2

    def numerators(x: np.ndarray) -> list[np.ndarray]:
        return [x[0] * np.array([1.0, -2.0, 1.0])] + [x[1 + 3 * i:4 + 3 * i] for i in range(len(sections) - 1)]

    def residual(x: np.ndarray) -> np.ndarray:
        response = x[0] * high_pass_zeros
        for b in numerators(x)[1:]:
            response = response * np.polyval(b[::-1], z_inverse)
        return weight * (np.log(np.abs(response / denominator_response)) - target)

    x0 = np.concatenate([[start[0][0]], *start[1:]])
    from scipy import optimize  # imported here: scipy.signal/optimize take ~1.5 s to load (ehers --help)

    fit = optimize.least_squares(residual, x0, method="lm", xtol=1e-12, ftol=1e-12, max_nfev=4000)
    return np.array([np.concatenate([b, a]) for b, a in zip(numerators(fit.x), denominators)])


def _bilinear_polynomial(polynomial: np.ndarray, scale: float) -> np.ndarray:
    """(1 + z^-1)^2 P(s) with s = scale (1 - z^-1)/(1 + z^-1), for deg P <= 2: coefficients in z^-1."""
    degree = len(polynomial) - 1
    result = np.zeros(3)
    for index, coefficient in enumerate(polynomial):
        power = degree - index
        term = polynomial_ascending.polymul(polynomial_ascending.polypow([1.0, -1.0], power),
                                            polynomial_ascending.polypow([1.0, 1.0], 2 - power))
        result += coefficient * scale**power * term
    return result


def _bilinear_scale(fs_hz: float, prewarp_hz: float) -> float:
    """2 fs, or w_c / tan(w_c T / 2) so that the analog frequency prewarp_hz maps onto itself."""
    if math.isnan(prewarp_hz):
        return 2.0 * fs_hz
    omega = 2.0 * math.pi * prewarp_hz
    return omega / math.tan(omega / (2.0 * fs_hz))


def _bilinear_section(section: AnalogSection, fs_hz: float, prewarp: bool) -> np.ndarray:
    denominator_scale = _bilinear_scale(fs_hz, section.denominator_hz if prewarp else math.nan)
    numerator_scale = (_bilinear_scale(fs_hz, section.numerator_hz)
                       if prewarp and not math.isnan(section.numerator_hz) else denominator_scale)
    numerator = _bilinear_polynomial(section.numerator, numerator_scale)
    denominator = _bilinear_polynomial(section.denominator, denominator_scale)
    return np.concatenate([numerator, denominator]) / denominator[0]


@functools.lru_cache(maxsize=256)
def _cached_sos(name: str, fs_hz: float, design: str) -> np.ndarray:
    if design == "fitted":
        sos = _fitted_sections(name, fs_hz)
        sos.setflags(write=False)
        return sos
    rows = []
    for section in weighting_sections(name):
        if design == "matched":
            rows.append(_matched_section(section, fs_hz))
        else:
            rows.append(_bilinear_section(section, fs_hz, prewarp=design == "prewarped"))
    sos = np.array(rows)
    sos.setflags(write=False)
    return sos


def design_weighting_sos(name: str, fs_hz: float, design: str = DEFAULT_DESIGN) -> np.ndarray:
    """Second-order sections (n, 6) [b0 b1 b2 1 a1 a2] of weighting ``name`` sampled at ``fs_hz``."""
    check_weighting_name(name)
    fs_hz = check_sampling_rate(fs_hz)
    return _cached_sos(name, fs_hz, design_for_rate(fs_hz, design)).copy()


def digital_response(name: str, fs_hz: float, frequency_hz, design: str = DEFAULT_DESIGN) -> np.ndarray:
    """Complex response of the digital weighting at ``frequency_hz`` (scipy.signal.sosfreqz)."""
    from scipy import signal

    _, response = signal.sosfreqz(design_weighting_sos(name, fs_hz, design),
                                  worN=np.atleast_1d(np.asarray(frequency_hz, dtype=float)), fs=fs_hz)
    return response


def worst_deviation(name: str, fs_hz: float, design: str = DEFAULT_DESIGN, low_hz: float | None = None,
                    high_hz: float | None = None, points: int = 2000) -> tuple[float, float]:
    """Largest |digital| / |analog| - 1 over ``low_hz``..``high_hz`` (default the verified band; log grid):
    (signed ratio - 1, frequency Hz)."""
    band = verified_band_hz(name, fs_hz)
    low_hz, high_hz = band[0] if low_hz is None else low_hz, band[1] if high_hz is None else high_hz
    frequency = np.geomspace(low_hz, high_hz, points)
    ratio = np.abs(digital_response(name, fs_hz, frequency, design)) / np.abs(weighting_response(name, frequency))
    worst = int(np.argmax(np.abs(ratio - 1.0)))
    return float(ratio[worst] - 1.0), float(frequency[worst])


@functools.lru_cache(maxsize=32)
def settling_time_s(name: str, fraction: float = SETTLING_FRACTION) -> float:
    """Time after which the analog weighting's response to a unit step stays below ``fraction``.

    Computed from the exact analog step response (scipy.signal.step of the zeros, poles and gain) on a
    grid 1/50 of the fastest pole period, over ten times the slowest pole's time constant.
    Wk, Wd, Wc, We, Wj: 1.9..2.2 s (0.4 Hz high-pass); Wf: 12.0 s (0.08 Hz high-pass).
    """
    from scipy import signal

    check_weighting_name(name)
    numerator, denominator = weighting_polynomials(name)
    system = signal.lti(*signal.tf2zpk(numerator, denominator))
    rates = np.abs(system.poles)
    step_s = 2.0 * math.pi / rates.max() / 50.0
    horizon_s = 10.0 / np.min(-np.real(system.poles))
    time, response = signal.step(system, T=np.arange(0.0, horizon_s, step_s))
    above = np.flatnonzero(np.abs(response) >= fraction)
    return float(time[above[-1]] + step_s) if above.size else 0.0


def settling_samples(name: str, fs_hz: float) -> int:
    """Samples needed for the weighting's start transient to settle (see :func:`settling_time_s`)."""
    return int(math.ceil(settling_time_s(name) * check_sampling_rate(fs_hz)))


def check_settled_length(sample_count: int, name: str, fs_hz: float) -> None:
    """Refuse a signal too short for weighting ``name`` to settle at ``fs_hz``."""
    needed = settling_samples(name, fs_hz)
    if sample_count < needed:
        raise ParameterError(
            f"signal length = {sample_count} samples ({sample_count / fs_hz:.3g} s) is too short for weighting "
            f"{name} to settle: at least {needed} samples ({settling_time_s(name):.3g} s at {fs_hz:g} Hz) are needed"
        )


class WeightingFilter:
    """Streaming weighting: feed chunks of shape (*batch_shape, n) and get the weighted chunks back.

    Holds the scipy.signal.sosfilt state ``zi`` (n_sections, *batch_shape, 2), so a signal fed in any
    chunking gives the same output as :func:`apply_weighting` on the whole signal.
    """

    def __init__(self, name: str, fs_hz: float, batch_shape: tuple[int, ...] = (), design: str = DEFAULT_DESIGN):
        from scipy import signal

        self.name = name
        self.fs_hz = check_sampling_rate(fs_hz)
        self.batch_shape = tuple(int(size) for size in batch_shape)
        self.sos = design_weighting_sos(name, fs_hz, design)
        #: sosfilt_zi: the sections' state (n_sections, 2) in the steady state of a unit constant input
        self.unit_state = signal.sosfilt_zi(self.sos)
        self._state: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the state: the next chunk starts a new signal."""
        self._state = None

    def process(self, chunk) -> np.ndarray:
        """Weight one chunk (*batch_shape, n); returns the weighted chunk, same shape."""
        values = np.asarray(chunk, dtype=float)
        if values.shape[:-1] != self.batch_shape or values.ndim != len(self.batch_shape) + 1:
            raise ParameterError(
                f"chunk shape = {values.shape} does not fit batch_shape {self.batch_shape} + (n,)"
            )
        if values.shape[-1] == 0:
            return values.copy()
        if self._state is None:
            first = values[..., 0]
            unit_state = self.unit_state.reshape((self.sos.shape[0],) + (1,) * first.ndim + (2,))
            self._state = unit_state * first[None, ..., None]
        from scipy import signal

        output, self._state = signal.sosfilt(self.sos, values, axis=-1, zi=self._state)
        return output


def apply_weighting(values, fs_hz: float, name: str, axis: int = -1, design: str = DEFAULT_DESIGN) -> np.ndarray:
    """Weight a whole signal (any batch shape; time along ``axis``) with weighting ``name``."""
    moved = np.moveaxis(np.asarray(values, dtype=float), axis, -1)
    weighted = WeightingFilter(name, fs_hz, moved.shape[:-1], design).process(moved)
    return np.moveaxis(weighted, -1, axis)
