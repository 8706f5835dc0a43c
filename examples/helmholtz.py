"""A 1 s Helmholtz run of the default (base) model at beta = 0.1 and its bridge-force plot.

    python examples/helmholtz.py [-o docs/img/helmholtz_beta01.png]

Base model: X string with torsion and bending stiffness, the synthetic 51-mode body
(modal_1d), hyperbolic friction, v_b = 0.05 m/s, F = 0.4 N (mid-wedge at beta = 0.1), the
sawtooth start of spec section 11.
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from bowsim_core import ModelParams, classify_run, simulate  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="helmholtz_beta01.png", help="PNG to write")
    args = ap.parse_args()

    params = ModelParams()  # spec section 3 defaults
    run = simulate(params, duration=1.0, v_b=0.05, F=0.4, beta=0.1)
    sig = run.internal
    fs = sig.sample_rate
    label = classify_run(sig.bridge_force_x, sig.state, fs, params.string.f0, 0.1, 0.05,
                         params.numerics.f_c)
    print(f"regime {label.regime}: period ratio q = {label.q:.4f}, slips/period k = {label.k:.3f}, "
          f"slip duty d = {label.d:.3f} (beta = 0.1)")

    t = np.arange(len(sig)) / fs
    last = t >= 0.96
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    a1.plot(1e3 * t[last], sig.bridge_force_x[last], lw=0.8)
    a1.set_ylabel("bridge force X (N)")
    a1.set_title(f"beta = 0.1, F = 0.4 N, v_b = 0.05 m/s: {label.regime}")
    a2.plot(1e3 * t[last], sig.contact_velocity[last], lw=0.8, color="C1")
    a2.set_ylabel("contact velocity (m/s)")
    a2.set_xlabel("time (ms)")
    fig.tight_layout()
    fig.savefig(args.output, dpi=110)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
