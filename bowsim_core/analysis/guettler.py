"""Attack transients from rest (issue 18): how a note starts, after Guettler (2002).

:func:`classify_transient` reads a run that starts with the bow (from ``bow_start``) and finds
the first of ``N_HELMHOLTZ`` consecutive Helmholtz periods, the time and number of periods
before it, the kind of pre-Helmholtz transient, and whether the attack is "perfect". Slip
events are the §14 step 2 slip episodes of the contact state; a period is the interval
between two slip onsets. The criteria are written down in docs/guettler.md.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from bowsim_core.analysis import classifier
from bowsim_core.errors import ParameterError
from bowsim_core.model.params import BETA_ALLOWED, beta_ok
from bowsim_core.model.states import STICK

N_HELMHOLTZ = 5
"""Consecutive Helmholtz periods that mark the end of the transient [E]."""
PERIOD_TOL = classifier.Q_TOL
"""A Helmholtz period lasts (1 ± PERIOD_TOL) N0 (§14 step 4's q tolerance)."""
KINDS = ("none", "prolonged", "multiple_slip", "both", "aperiodic", "no_slip")
"""Kinds of pre-Helmholtz transient: none (a perfect attack), prolonged periods, multiple
slipping, both, aperiodic (neither: periods of the right length with a wrong slip), no_slip
(the string never slipped)."""
KIND_CODE = {name: code for code, name in enumerate(KINDS)}
# per-period marks
HELMHOLTZ, PROLONGED, MULTIPLE, OTHER = "H", "P", "M", "A"


@dataclasses.dataclass(frozen=True)
class Transient:
    """The attack transient of one run.

    Attributes
    ----------
    reached : bool
        Whether N_HELMHOLTZ consecutive Helmholtz periods occur in the run.
    time_s : float
        From ``bow_start`` to the slip that starts the first of them [s] (NaN if not reached).
    periods : int
        Periods (slip-onset intervals) before it (-1 if not reached).
    kind : str
        One of `KINDS`, from the periods before it (all periods if not reached).
    perfect : bool
        The first slip already starts Helmholtz motion (``periods == 0``).
    n_slips : int
        Slip episodes after ``bow_start``.
    first_slip_s : float
        From ``bow_start`` to the first slip onset [s] (NaN without a slip).
    marks : str
        One letter per period: H Helmholtz, P prolonged, M multiple slip, A other.
    """

    reached: bool
    time_s: float
    periods: int
    kind: str
    perfect: bool
    n_slips: int
    first_slip_s: float
    marks: str


def slip_episodes(state, min_slip: int = classifier.MIN_SLIP) -> tuple[np.ndarray, np.ndarray]:
    """Return the slip episodes of a contact-state array (§14 step 2).

    They are maximal runs of non-stick samples, merged across stick gaps shorter than
    ``classifier.MERGE_GAP`` samples, then runs shorter than ``min_slip`` samples (§14:
    ``classifier.MIN_SLIP``) dropped. Returns (first sample, end sample (exclusive)).
    """
    slip = np.asarray(state) != STICK
    edges = np.diff(np.concatenate(([0], slip.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    if starts.size:
        keep = np.concatenate(([True], starts[1:] - ends[:-1] >= classifier.MERGE_GAP))
        starts, ends = starts[keep], np.concatenate((ends[:-1][keep[1:]], ends[-1:]))
    long = ends - starts >= min_slip
    return starts[long], ends[long]


def period_marks(starts, ends, n: int, N0: float, beta: float, f0_over_fc: float) -> str:
    """Return one mark per period between slip onsets.

    Also one for the open period after the last onset when it is already longer than
    (1 + PERIOD_TOL) N0; ``n`` samples in the run, N0 = f_s/f0.

    * H: |T/N0 - 1| <= PERIOD_TOL and the slip's share d of the period within the §14
      Helmholtz duty bounds [0.5 β, 1.6 β + 3 f0/f_c];
    * M: d above that bound (the string slips too long: §14 step 4's multiple slip), or
      T < (1 - PERIOD_TOL) N0 (another slip within the nominal period);
    * P: T > (1 + PERIOD_TOL) N0 with d within the bound (the string sticks too long: a
      prolonged period);
    * A: a period of the right length whose slip is shorter than 0.5 β.
    """
    d_lo = classifier.D_LO_BETA * beta
    d_hi = classifier.D_HI_BETA * beta + classifier.D_HI_FC * f0_over_fc
    marks = []
    for T, slip in zip(np.diff(starts), (ends - starts)[:-1], strict=True):
        q, d = T / N0, slip / T
        if d > d_hi or q < 1 - PERIOD_TOL:
            marks.append(MULTIPLE)
        elif q > 1 + PERIOD_TOL:
            marks.append(PROLONGED)
        else:
            marks.append(HELMHOLTZ if d >= d_lo else OTHER)
    if starts.size and n - starts[-1] > (1 + PERIOD_TOL) * N0:  # the open last period
        marks.append(MULTIPLE if (ends[-1] - starts[-1]) / (n - starts[-1]) > d_hi
                     else PROLONGED)
    return "".join(marks)


def _kind(marks: str) -> str:
    if not marks:
        return "none"
    prolonged, multiple = PROLONGED in marks, MULTIPLE in marks
    if prolonged and multiple:
        return "both"
    return "prolonged" if prolonged else "multiple_slip" if multiple else "aperiodic"


def classify_transient(state, fs: float, f0: float, beta: float, f_c: float, *,
                       bow_start: float = 0.0, n_helmholtz: int = N_HELMHOLTZ,
                       min_slip: int = classifier.MIN_SLIP) -> Transient:
    """Classify the attack transient of a run (module docstring, docs/guettler.md).

    :param state: contact state per sample (uint8, `bowsim_core.model.states`), from t = 0.
    :param fs: sample rate of ``state`` [Hz]; :param f0: nominal fundamental [Hz].
    :param beta: bow position (fraction of L); :param f_c: the model's low-pass cutoff [Hz].
    :param bow_start: when the bow starts moving [s] (slips before it are ignored).
    :param n_helmholtz: consecutive Helmholtz periods that end the transient.
    :param min_slip: shortest slip episode counted [samples] (§14 step 2; docs/guettler.md
        shows what a larger one changes).
    :raises ParameterError: a value outside its range.
    """
    for name, value, ok, allowed in (
            ("fs", fs, fs > 0, "(0, inf) Hz"), ("f0", f0, 0 < f0 < fs / 2, "(0, fs/2) Hz"),
            ("beta", beta, beta_ok(beta), BETA_ALLOWED), ("f_c", f_c, f_c > 0, "(0, inf) Hz"),
            ("bow_start", bow_start, bow_start >= 0, "[0, inf) s")):
        if not (math.isfinite(value) and ok):
            raise ParameterError(name, value, allowed)
    for name, value in (("n_helmholtz", n_helmholtz), ("min_slip", min_slip)):
        if int(value) != value or value < 1:
            raise ParameterError(name, value, "integers >= 1")
    s = np.asarray(state)
    if s.ndim != 1:
        raise ParameterError("state", f"shape {s.shape}", "a 1-D array")
    n0 = int(math.ceil(bow_start * fs))
    starts, ends = slip_episodes(s[n0:], int(min_slip))
    marks = period_marks(starts, ends, s.size - n0, fs / f0, beta, f0 / f_c)
    first = float(starts[0]) / fs if starts.size else math.nan
    i = marks.find(HELMHOLTZ * int(n_helmholtz))
    if i < 0:
        return Transient(False, math.nan, -1, _kind(marks) if starts.size else "no_slip",
                         False, int(starts.size), first, marks)
    return Transient(True, float(starts[i]) / fs, i, _kind(marks[:i]), i == 0,
                     int(starts.size), first, marks)


ATTACK_TOL = 0.05
"""Relative tolerance of a measured attack [E]: the bow speed's deviation from a·t over the
ramp (relative to the final speed), and the change of F and β over it."""


@dataclasses.dataclass(frozen=True)
class Attack:
    r"""A Guettler attack measured from a gesture's control samples (:func:`measure_attack`).

    Attributes
    ----------
    start_s : float
        Bow start: the last zero-speed sample before the bow moves [s].
    a : float
        Acceleration [m/s²], the least-squares slope of \|v_b\| from the bow start.
    v_final : float
        Bow speed after the ramp [m/s] (signed).
    F : float
        Force over the ramp (its median) [N].
    beta : float
        Bow position over the ramp (its median).
    ramp_end_s : float
        First sample at the final speed [s].
    """

    start_s: float
    a: float
    v_final: float
    F: float
    beta: float
    ramp_end_s: float


def measure_attack(t, velocity, force, beta) -> tuple[Attack | None, str]:
    """Measure the attack a gesture plays, from its control samples since the run's start.

    The bow must be at rest at the first sample, then speed up at a constant acceleration
    (within `ATTACK_TOL` of a·t) at a constant F and β (within `ATTACK_TOL`) to a speed
    it holds: an ``attack`` segment (`bowsim_core.gesture.script.attack_speed`), or any recorded
    gesture that does the same.

    :param t: sample times [s], increasing; :param velocity: v_b [m/s];
    :param force: F_nom [N]; :param beta: β, all of the same length.
    :returns: ``(attack, "")``; ``(None, "")`` while the samples end before the ramp does;
        ``(None, why)`` if the gesture is not an attack.
    """
    t, v, F, b = (np.asarray(x, dtype=np.float64) for x in (t, velocity, force, beta))
    moving = np.flatnonzero(v != 0.0)
    if moving.size == 0:
        return None, ""
    k0 = int(moving[0]) - 1
    if k0 < 0:
        return None, f"the bow moves at the first control sample (v_b = {v[0]:g} m/s)"
    s = np.sign(v[k0 + 1]) * v[k0:]  # speed in the direction the bow starts in
    stops = np.flatnonzero(np.diff(s) <= 0.0)
    if stops.size == 0:
        return None, ""
    m = int(stops[0])  # s[m] is the final speed: the first sample it is held at
    tau, ramp = t[k0:k0 + m] - t[k0], s[:m]
    if m < 2:
        return None, (f"the bow reaches {s[m]:g} m/s within one control sample: no "
                      "measurable acceleration")
    a = float(tau @ ramp / (tau @ tau))
    end = k0 + m + 1
    if not np.all(F[k0:end] > 0):
        return None, "the bow force is 0 during the ramp"
    checks = (("bow speed", np.max(np.abs(ramp - a * tau)) / s[m], "differs from a·t by"),
              ("force", np.ptp(F[k0:end]) / np.max(F[k0:end]), "changes by"),
              ("beta", np.ptp(b[k0:end]) / np.max(b[k0:end]), "changes by"))
    for what, dev, verb in checks:
        if dev > ATTACK_TOL:
            return None, (f"the {what} {verb} {100 * dev:.3g} % during the ramp (more than "
                          f"{100 * ATTACK_TOL:g} %)")
    return Attack(float(t[k0]), a, float(v[k0 + m]), float(np.median(F[k0:end])),
                  float(np.median(b[k0:end])), float(t[k0 + m])), ""
