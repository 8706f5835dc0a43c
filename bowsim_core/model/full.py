"""Filters, tables and state of the full model (physics core II) for one (params, beta).

`bowsim_core.model.simulator.Simulator` uses :class:`FullModel` whenever a core II feature is on
(dual polarisation, modal_2d, longitudinal hair, stick modes) and the base-model `_Model`
otherwise; both present the same interface (``reset``, ``run``, ``diagnostics``) and give
SignalBlocks with every field filled.

Design notes: docs/modules.md (`bowsim_core/model/full.py`).
"""

from __future__ import annotations

import numpy as np

from bowsim_core.io.data import load_body_table, load_stick_table
from bowsim_core.model import config
from bowsim_core.model.base import model_diagnostics, probe_filter, run_fixed, shared_scalars, start
from bowsim_core.model.body import ModalBody
from bowsim_core.model.fftconv import build_bank
from bowsim_core.model.friction import load_line_impedance
from bowsim_core.model.initial import SAWTOOTH
from bowsim_core.model.kernel import (
    CH_BL,
    CH_BT,
    CH_CFR,
    CH_CTIP,
    CH_DB,
    CH_DBY,
    CH_DF,
    CH_DFY,
    CH_E,
    CH_EY,
    CH_TB,
    CH_TF,
    CH_UFR,
    CH_UTIP,
    F_DUAL,
    F_HAIR_L,
    F_STICK,
    N_CH,
    N_CS,
    N_IS,
    N_ROLES,
    O_PDX,
    O_PDY,
    O_PVX,
    O_PVY,
    P_ZBL,
    P_ZBT,
    P_ZC,
    P_ZEFF,
    R_CFR,
    R_CTIP,
    R_TB,
    R_TF,
    R_TIP_L,
    R_TIP_T,
    R_UFR,
    R_UTIP,
    R_XB,
    R_XF,
    R_YB,
    R_YF,
    S_PROBE_X,
    S_PROBE_Y,
    Junctions,
    Scalars,
    modal_arrays,
)
from bowsim_core.model.params import validate_controls
from bowsim_core.model.reflection import hair_filters, string_filters

__all__ = ["FullModel", "uses_full_model"]

def uses_full_model(features) -> bool:
    """Whether a feature set needs the core II loop (any of dual, modal_2d, hair, stick)."""
    return bool(features.dual_polarization or features.body == "modal_2d"
                or features.hair_longitudinal or features.stick_modes)


class FullModel:
    """Everything the core II step loop needs for one parameter set and beta.

    The step loop is that of `bowsim_core.model.kernel`.

    :param params: `bowsim_core.model.params.ModelParams` (any legal feature combination, §1.1).
    :param beta: bow position x_b/L in (0, 0.5).
    :param block_override: force one FFT block size for every convolver (tests).
    """

    def __init__(self, params, beta: float, block_override: int | None = None,
                 probe: bool = True) -> None:
        validate_controls(beta=beta)
        self.params, self.beta = params, float(beta)
        s, num, feat, hp = params.string, params.numerics, params.features, params.hair
        self.fs, self.f0 = float(num.fs), float(s.f0)
        self.modal = feat.body != "rigid"
        self.core2 = True
        dual, hair_l, stick = feat.dual_polarization, feat.hair_longitudinal, feat.stick_modes
        self.filters = fl = {**string_filters(params, beta),
                             **hair_filters(params, config.HAIR_ENERGY_WINDOW)}
        roles = np.full(N_ROLES, -1, np.int64)
        convs: list[tuple[int, object]] = []

        def add(role, ch, filt):
            roles[role] = len(convs)
            convs.append((ch, filt))

        def add_hair(line, r_frog, ch_frog, r_tip, ch_tip, r_tip_in, ch_tip_out):
            """Add the convolvers of hair line ``line`` ("t" or "l").

            They are the frog round trip, and the tip round trip (rigid tip) or, with stick
            modes, its contact -> tip and tip -> contact legs.
            """
            add(r_frog, ch_frog, fl[f"hair_{line}_frog"])
            if stick:
                add(r_tip_in, ch_tip, fl[f"hair_{line}_tip_out"])
                add(r_tip, ch_tip_out, fl[f"hair_{line}_tip_back"])
            else:
                add(r_tip, ch_tip, fl[f"hair_{line}_tip"])

        # the beta-independent lines first: the moving bow keeps them (`bowsim_core.model.moving`)
        if dual:  # §7.2
            add_hair("t", R_CFR, CH_CFR, R_CTIP, CH_CTIP, R_TIP_T, CH_BT)
        if hair_l:  # §8
            add_hair("l", R_UFR, CH_UFR, R_UTIP, CH_UTIP, R_TIP_L, CH_BL)
        self.n_free = len(convs)
        add(R_XB, CH_E if self.modal else CH_DB, fl["string_bridge"])
        add(R_XF, CH_DF, fl["string_finger"])
        if feat.torsion:
            add(R_TB, CH_TB, fl["torsion_bridge"])
            add(R_TF, CH_TF, fl["torsion_finger"])
        if dual:  # §7.1
            add(R_YB, CH_EY if self.modal else CH_DBY, fl["string_bridge"])
            add(R_YF, CH_DFY, fl["string_finger"])
        self.roles = roles
        self._convs = convs
        self.bank = build_bank([(ch, f.offset, f.kernel) for ch, f in convs], N_CH,
                               block_override)
        Z0, Zt = float(s.Z0), float(s.Z_t)
        # the probe filter of the base model (same rule, same delay), on X and Y
        self.probe = probe_filter(self, probe)
        self.probe_finger = float(num.probe_position) > self.beta * s.L
        probes = ((O_PVX, O_PDX, S_PROBE_X), (O_PVY, O_PDY, S_PROBE_Y))
        shared_scalars(self, probes[:1 + int(dual)])
        self.pv[P_ZEFF] = load_line_impedance(Z0, Zt if feat.torsion else None)  # (T1)
        self.pv[P_ZC] = load_line_impedance(Z0, Zt if feat.torsion else None,
                                            hp.Z_bL0 if hair_l else None)  # (L1)
        self.pv[P_ZBT], self.pv[P_ZBL] = hp.Z_bt0, hp.Z_bL0
        self.flags[F_DUAL] = int(dual)
        self.flags[F_HAIR_L] = int(hair_l)
        self.flags[F_STICK] = int(stick)
        body = (ModalBody.from_table(load_body_table(params.body.table), self.fs, Z0,
                                     feat.body) if self.modal else None)
        self.stick = None
        if stick:  # §9.1: drop the impedance of a hair line that is off
            self.stick = ModalBody.from_stick_table(
                load_stick_table(params.stick.table), self.fs, hp.Z_bL0 if hair_l else 0.0,
                hp.Z_bt0 if dual else 0.0, params.stick.Q)
        self.junc = Junctions(*modal_arrays(body), *modal_arrays(self.stick))
        self.cs = np.zeros(N_CS)
        self.istate = np.zeros(N_IS, np.int64)
        self.scal = Scalars(self.roles, self.pv, self.flags, self.cs, self.istate)

    def diagnostics(self) -> dict:
        """Per-filter design diagnostics plus the convolver layout (spec §12)."""
        feat = self.params.features
        return model_diagnostics(self, [filt for _, filt in self._convs],
                            features={"dual_polarization": feat.dual_polarization,
                                      "hair_longitudinal": feat.hair_longitudinal,
                                      "stick_modes": feat.stick_modes})

    def reset(self, F0: float, v_b0: float, initial: str = SAWTOOTH) -> None:
        """Start (§11): X histories of ``initial`` (sawtooth or rest), everything else zero.

        Everything else (Y, hair, modes) is zero; the contact state is stick.
        """
        start(self, F0, v_b0, initial)

    def run(self, n0: int, F, v_b, f_drive):
        """Advance by len(v_b) steps from global step n0; returns a SignalBlock."""
        return run_fixed(self, n0, F, v_b, f_drive)
