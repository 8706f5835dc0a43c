"""Bow-point velocity and slip onsets of three attacks from rest (docs/guettler.md figure).

Run from the repository root: ``python docs/guettler/attack_waveforms.py`` writes
``docs/guettler/attack_waveforms.png`` (M2 features, β = 0.1, v_final = 0.1 m/s).
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from bowsim_core.analysis.guettler import classify_transient, slip_episodes  # noqa: E402
from bowsim_core.analysis.schelleng import preset_params  # noqa: E402
from bowsim_core.gesture.script import attack_speed  # noqa: E402
from bowsim_core.model.simulator import simulate  # noqa: E402

CASES = ((2.0, 0.1), (2.0, 0.5), (0.5, 1.5))
"""(a [m/s²], F [N]) of the three panels."""


def main() -> None:
    p = preset_params("M2")
    fs, T = p.numerics.fs, 0.12
    t = np.arange(int(T * fs)) / fs
    fig, axes = plt.subplots(len(CASES), 1, figsize=(10, 8), sharex=True)
    for ax, (a, F) in zip(axes, CASES, strict=True):
        blk = simulate(p, T, v_b=attack_speed(t, a, 0.1), F=F, beta=0.1, initial="rest").internal
        tr = classify_transient(blk.state, fs, p.string.f0, 0.1, p.numerics.f_c)
        starts, _ = slip_episodes(blk.state)
        ax.plot(t * 1e3, blk.bow_point_velocity, lw=0.6, label="v_tr (bow-point velocity)")
        ax.plot(t * 1e3, blk.nominal_bow_velocity, "k--", lw=0.8, label="v_b")
        for k in starts:
            ax.axvline(k / fs * 1e3, color="r", lw=0.3, alpha=0.5)
        ax.set_ylabel("m/s")
        ax.set_title(f"a = {a:g} m/s², F = {F:g} N: {starts.size} slips (red) in {T:g} s, first "
                     f"at {tr.first_slip_s * 1e3:.1f} ms; kind {tr.kind}; periods "
                     f"{tr.marks[:16]}…", fontsize=8)
        ax.legend(fontsize=7, loc="lower left")
    axes[-1].set_xlabel("time from the bow start [ms]")
    fig.savefig(Path(__file__).with_suffix(".png"), dpi=110, bbox_inches="tight")


if __name__ == "__main__":
    main()
