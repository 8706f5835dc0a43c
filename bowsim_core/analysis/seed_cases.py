"""The seed paper's two reference cases as a command: ``bowsim seed-case dual|hair``.

* ``dual`` (seed Fig. 3a, spec §7.3, §16 item 20): beta = 0.037, F = 0.544 N, v_b = 0.05 m/s,
  dual polarisation with the modal_2d body (torsion and stiffness on). Prints the amplitude of
  F_fluc (half peak-to-peak) in N and as % of F_nom, and the ratio of the Y to the X velocity
  amplitude at the bow (V_match against v_tr). The seed reports 5.5 % with its measured cello.
* ``hair`` (seed Fig. 4a, spec §8, §16 item 21): beta = 0.02, F = 2.11 N, modal_1d body,
  longitudinal hair with rigid frog and tip, dual polarisation off. Prints the range and mean of
  V_bEff and its dominant frequencies. The seed reports -0.15 ... 0.25 m/s, 147 Hz and 1770 Hz.

Figures are taken over the last 0.4 of the run (the §14 window). ``--plot out.png`` draws the
last 25 ms like the seed's figures. The body and stick tables are the SYNTHETIC defaults, so
the dual-polarisation figure is not expected to equal the seed's (it is body-dependent).
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from bowsim_core.io.outputs import OutputPath, atomic_output
from bowsim_core.model.params import ModelParams

__all__ = ["CASES", "run_case", "build_parser", "run"]

V_B = 0.05
CASES = {
    "dual": dict(beta=0.037, F=0.544, features=dict(body="modal_2d", dual_polarization=True)),
    "hair": dict(beta=0.02, F=2.11, features=dict(body="modal_1d", hair_longitudinal=True)),
}
SEED = {"dual": "F_fluc amplitude 0.03 N = 5.5 % of F_nom (measured cello)",
        "hair": "V_bEff from -0.15 to 0.25 m/s; dominant components 147 Hz and 1770 Hz"}


def _peaks(x, fs, lo_hz, hi_hz):
    """Frequency (Hz) of the largest Hann-windowed spectral peak of x in [lo_hz, hi_hz]."""
    spec = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(x.size), 4 * x.size))
    f = np.fft.rfftfreq(4 * x.size, 1.0 / fs)
    band = (f >= lo_hz) & (f <= hi_hz)
    return float(f[band][np.argmax(spec[band])])


def run_case(name: str, duration: float = 1.0, params: ModelParams | None = None):
    """Simulate one reference case; returns (figures dict, internal SignalBlock).

    :param name: ``"dual"`` or ``"hair"``.
    :param duration: run length (s); figures use its last 40 %.
    :param params: base parameters (default ``ModelParams()``); the case sets the features.
    """
    from bowsim_core.analysis.classifier import classify_run
    from bowsim_core.model.simulator import simulate

    case = CASES[name]
    p = params or ModelParams()
    p = dataclasses.replace(p, features=dataclasses.replace(p.features, **case["features"]))
    blk = simulate(p, duration, v_b=V_B, F=case["F"], beta=case["beta"]).internal
    fs = blk.sample_rate
    w = slice(blk.state.size - int(0.4 * blk.state.size), None)
    lab = classify_run(blk.bridge_force_x, blk.state, fs, p.string.f0, case["beta"], V_B,
                       p.numerics.f_c)
    fig = {"case": name, "beta": case["beta"], "F_nom_N": case["F"], "v_b_m_s": V_B,
           "duration_s": duration, "regime": lab.regime}
    if name == "dual":
        amp = 0.5 * float(np.ptp(blk.fluctuating_force[w]))
        fig.update(F_fluc_amplitude_N=amp, F_fluc_percent_of_F_nom=100.0 * amp / case["F"],
                   F_eff_min_N=float(blk.effective_force[w].min()),
                   F_eff_max_N=float(blk.effective_force[w].max()),
                   Y_over_X_velocity_amplitude=float(np.ptp(blk.match_velocity[w])
                                                     / np.ptp(blk.bow_point_velocity[w])))
    else:
        v = blk.effective_bow_velocity[w]
        fig.update(V_bEff_min_m_s=float(v.min()), V_bEff_max_m_s=float(v.max()),
                   V_bEff_mean_m_s=float(v.mean()),
                   dominant_below_1kHz_hz=_peaks(v, fs, 20.0, 1000.0),
                   dominant_above_1kHz_hz=_peaks(v, fs, 1000.0, 6000.0))
    return fig, blk


def _plot(name: str, blk, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = int(0.025 * blk.sample_rate)
    t = 1e3 * np.arange(n) / blk.sample_rate
    sl = slice(blk.state.size - n, None)
    fig, ax = plt.subplots(figsize=(8, 4.4), layout="constrained")
    if name == "dual":  # seed Fig. 3a
        ax.plot(t, blk.effective_force[sl], "b-.", label="F_eff (N)")
        ax.plot(t, blk.match_velocity[sl], "r--", label="Y velocity at the bow, V_match (m/s)")
        ax.plot(t, blk.bow_point_velocity[sl], "g-", label="X velocity at the bow, v_tr (m/s)")
        ax.set_title("dual polarisation: beta = 0.037, F = 0.544 N (SYNTHETIC body)")
    else:  # seed Fig. 4a
        ax.plot(t, blk.effective_bow_velocity[sl], "k-", label="V_bEff (m/s)")
        ax.axhline(V_B, color="0.5", ls=":", label="v_b")
        ax.set_title("longitudinal hair: beta = 0.02, F = 2.11 N, Z_bL0 = 4 N s/m")
    ax.set_xlabel("time in the last 25 ms (ms)")
    # below the axes: inside, F_eff (near F_nom, at the top) runs under any corner
    fig.legend(loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def build_parser(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``bowsim seed-case``."""
    parser.add_argument("case", choices=sorted(CASES),
                        help="dual: beta 0.037, F 0.544 N, dual polarisation (seed Fig. 3a); "
                             "hair: beta 0.02, F 2.11 N, longitudinal hair (seed Fig. 4a)")
    parser.add_argument("--duration", type=float, default=1.0,
                        help="run length in s (default 1.0; figures use the last 40 %%)")
    parser.add_argument("--plot", type=OutputPath, metavar="PNG",
                        help="write a plot of the last 25 ms")


def run(args: argparse.Namespace) -> int:
    """Run the case and print its figures next to the seed's."""
    from bowsim_core.errors import ParameterError

    if not (np.isfinite(args.duration) and args.duration >= 0.05):
        raise ParameterError("--duration", args.duration, "[0.05, inf) s")
    fig, blk = run_case(args.case, args.duration)
    width = max(len(k) for k in fig)
    for key, value in fig.items():
        text = f"{value:.4g}" if isinstance(value, float) else str(value)
        print(f"{key:<{width}}  {text}")
    print(f"{'seed':<{width}}  {SEED[args.case]}")
    if args.plot:
        _plot(args.case, blk, args.plot)
        print(f"{'plot':<{width}}  {args.plot}")
    return 0
