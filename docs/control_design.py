"""Controller design with python-control: regenerates components/_gains.py and docs/control/*.png.

Run:  /work/venv/bin/python docs/control_design.py

Design (see docs/control.md):

1. Speed loop.  Reduced longitudinal model (the slip mode is ~100x faster than the
   vehicle, so the track behaves as a velocity source through the motor resistance):
       M_eq dv/dt = b V - d v - R,  b = n N K_t / (r R_a),  d = b K_e N / r,
       M_eq = M + J / r^2.
   Augmented with the integrator xi' = v_ref - v, state feedback u = -K [v, xi] placed
   with control.place at P_SPEED; then kp_v = K[0], ki_v = -K[1] (a PI on v_ref - v).
   Margins and step response are checked on the full two-state model (sprocket speed
   omega and v, linearised traction F(i) at the operating slip).
2. Slip limiter.  At fixed v the sprocket mode is first order with static gain
   G_i(0) = d i / d V.  k_slip = G_LOOP_SLIP / G_i(0) at the reference slip (where dF/di is
   smallest, the most sensitive point), so the sampled loop (sample time >> the slip time
   constant) is a static map of gain G_LOOP_SLIP < 1: stable for every step size.
3. Cushion loop.  Quasi-static sinkage z = z0 - (A_C / k_s) p with the fan law p = kappa w^2
   and the fan lag tau_fan: linearised dz = -g dw_f, tau w_f' = w_cmd - w_f.  Augmented with
   xi' = z - z_ref, placed at P_CUSHION; kp_z = K[0]/g, ki_z = -K[1].  Margins and step
   response on the full model including the heave mode M z'' + c_z z' + k_s z = -A_C dp.
4. Sampling check (no re-design).  The controller FMU holds the commands it computes at the end
   of each communication step (fmus/controller_fmu.py): with the step T_s (10 ms) and the error
   e_k of the inputs held over [t_k, t_k+1], the integrator integrates e_k exactly over the step
   and the command output at t_k+1 is V_k+1 = kp e_k + ki xi_k+1, i.e. C(z) = kp z^-1 +
   ki T_s / (z - 1).  Loops: the full models discretised with a zero-order hold at T_s
   (control.c2d), C(z), and the measurement latency z^-L of L = 0 (Gauss-Seidel: the estimator's
   100 Hz measurements are of the same step) to 2 steps (Jacobi, libcosim, ecos).
   digital_check() returns the margins and the largest closed-loop pole modulus of each loop
   and latency; tests/test_controller.py asserts them.
"""
from __future__ import annotations

import datetime
import math
from pathlib import Path

import control
import numpy as np

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from heactv.components.controller import ControllerParams, F_PEAK, X_PEAK, slip_reference, wong_bracket

ROOT = Path(__file__).resolve().parents[1]
GAINS = ROOT / "components" / "_gains.py"
FIGS = ROOT / "docs" / "control"

# -- design choices -------------------------------------------------------------------
P_SPEED = [-3.0, -6.0]        # speed loop closed-loop poles [1/s]: settling ~1.5 s, no overshoot
G_LOOP_SLIP = 0.5             # static loop gain of the slip limiter
P_CUSHION = [-1.0, -2.5]      # cushion loop poles [1/s]: below the heave mode (~10 rad/s)

# -- plant assumptions used only for the design (documented in docs/control.md) ---------
M = 3433.5 / 9.81             # vehicle mass [kg] (P1 Table 1 weight)
J_SPROCKET = 0.5              # inertia at the sprocket [kg m2] (= electrical.py J, an assumption there)
G0 = 9.81
W = 3433.5                    # weight [N]
B_T, L_T = 0.254, 1.00        # track width and contact length [m] (P1 Table 1)
K_P, M_M = 59650.0, 7420.0    # Sarawak peat (P2 Table 1) [N/m3]
C_Z = 3500.0                  # terrain heave damping [N s/m] (terrain.py assumption)
D_H = 4 * B_T * L_T / (2 * (L_T + B_T))   # track hydraulic diameter (P1 Eq. 6)


def fan_gain():
    """kappa in p = kappa w^2 (steady fan curve against the skirt orifice; plenum.py model)."""
    try:
        from heactv.components.plenum import PlenumParams
        pp = PlenumParams()
        dp_max, q_max, w_ref, h_c, L_c, D_c, rho, tau = (pp.dp_max, pp.Q_max, pp.omega_ref, pp.h_c,
                                                        pp.L_c, pp.D_c, pp.rho, pp.tau_fan)
    except Exception:  # plenum.py not available: its documented defaults
        dp_max, q_max, w_ref, h_c, L_c, D_c, rho, tau = 4000.0, 0.8, 300.0, 0.003, 2.96, 0.6, 1.2, 0.5
    # fan: Q = Q_max sqrt(s^2 - p/dp_max), s = w/w_ref; skirt: Q = c sqrt(p), c = h_c L_c D_c sqrt(2/rho)
    # => p = Q_max^2 s^2 / (Q_max^2/dp_max + c^2)
    c = h_c * L_c * D_c * math.sqrt(2.0 / rho)
    kappa = q_max ** 2 / w_ref ** 2 / (q_max ** 2 / dp_max + c * c)
    return kappa, tau


def speed_design(cp: ControllerParams):
    n, N, r = cp.n_motors, cp.gear, cp.r_sprocket
    b = n * N * cp.eta_g * cp.K_t / (r * cp.R_a)   # N/V
    d = b * cp.K_e * N / r                      # N s/m
    M_eq = M + J_SPROCKET / r ** 2
    # augmented [v, xi], xi' = v_ref - v
    A = np.array([[-d / M_eq, 0.0], [-1.0, 0.0]])
    B = np.array([[b / M_eq], [0.0]])
    K = control.place(A, B, P_SPEED)
    kp, ki = float(K[0, 0]), float(-K[0, 1])
    # full model around the operating point: F(i0) = R_est
    F0 = cp.F_traction_max / F_PEAK
    from scipy.optimize import brentq
    x0 = brentq(lambda x: F0 * wong_bracket(x) - cp.R_est, 1e-9, X_PEAK)
    i0 = x0 * cp.K_w / cp.L_track
    v0 = cp.v_target
    w0 = v0 / (r * (1 - i0))
    h = 1e-7
    F_i = F0 * (wong_bracket((i0 + h) * cp.L_track / cp.K_w) - wong_bracket((i0 - h) * cp.L_track / cp.K_w)) / (2 * h)
    c_v = n * N * cp.eta_g * cp.K_t / cp.R_a    # N m / V at the sprocket
    c_w = c_v * cp.K_e * N                      # N m s / rad (electrical.py: J w' = 2 G eta K_t i - F r)
    di_dw, di_dv = (1 - i0) / w0, -1.0 / (r * w0)
    # J w' = c_v V - c_w w - r F(i);  M v' = F(i) - R
    Af = np.array([[(-c_w - r * F_i * di_dw) / J_SPROCKET, -r * F_i * di_dv / J_SPROCKET],
                   [F_i * di_dw / M, F_i * di_dv / M]])
    Bf = np.array([[c_v / J_SPROCKET], [0.0]])
    Pf = control.ss(Af, Bf, [[0.0, 1.0]], [[0.0]])
    C = control.tf([kp, ki], [1.0, 0.0])
    L = C * Pf
    gm, pm, sm, wcg, wcp, wms = control.stability_margins(L)
    T = control.feedback(L, 1)
    return dict(kp=kp, ki=ki, b=b, d=d, M_eq=M_eq, i0=i0, F_i=F_i, Af=Af, Pf=Pf, L=L, T=T,
                gm=gm, pm=pm, sm=sm, wcg=wcg, wcp=wcp, cl_poles=np.sort_complex(control.poles(T)),
                c_v=c_v, c_w=c_w, w0=w0, F0=F0, V0=(cp.R_est + d * v0) / b)


def slip_design(cp: ControllerParams, sd):
    n, N, r = cp.n_motors, cp.gear, cp.r_sprocket
    i_ref = slip_reference(cp)
    v0 = cp.v_target
    w_ref = v0 / (r * (1 - i_ref))
    h = 1e-7
    F_i = sd["F0"] * (wong_bracket((i_ref + h) * cp.L_track / cp.K_w)
                      - wong_bracket((i_ref - h) * cp.L_track / cp.K_w)) / (2 * h)
    di_dw = (1 - i_ref) / w_ref
    # J dw' = c_v dV - (c_w + r F_i di/dw) dw ;  di = di/dw dw
    a = (sd["c_w"] + r * F_i * di_dw) / J_SPROCKET
    G = control.tf([sd["c_v"] / J_SPROCKET * di_dw], [1.0, a])
    G0_ = float(np.real(control.dcgain(G)))
    k_slip = G_LOOP_SLIP / G0_
    Ls = k_slip * G
    gm, pm, sm, wcg, wcp, wms = control.stability_margins(Ls)
    Gd = control.c2d(control.ss(G), 0.01, "zoh")
    zcl = np.linalg.eigvals(Gd.A - Gd.B @ (k_slip * Gd.C))
    return dict(k_slip=k_slip, i_ref=i_ref, a=a, G0=G0_, gm=gm, pm=pm, wcp=wcp, z_cl_10ms=zcl, F_i=F_i)


def cushion_design(cp: ControllerParams):
    kappa, tau = fan_gain()
    A_t = 2 * B_T * L_T
    z_ref = cp.z_ref
    k_s = A_t * (K_P + 8 * M_M * z_ref / D_H)           # d F_support / dz at z_ref
    F_track = A_t * (K_P * z_ref + 4 * M_M * z_ref ** 2 / D_H)
    p0 = max(W - F_track, 0.0) / cp.A_C                 # cushion pressure that holds z_ref
    w0 = math.sqrt(p0 / kappa)
    g = cp.A_C * 2 * kappa * w0 / k_s                   # m per rad/s
    A = np.array([[-1.0 / tau, 0.0], [-g, 0.0]])
    B = np.array([[1.0 / tau], [0.0]])
    K = control.place(A, B, P_CUSHION)
    kp, ki = float(K[0, 0] / g), float(-K[0, 1])
    # full model: states [w_f, z, z_dot]; input w_cmd; output z
    Af = np.array([[-1.0 / tau, 0.0, 0.0],
                   [0.0, 0.0, 1.0],
                   [-cp.A_C * 2 * kappa * w0 / M, -k_s / M, -C_Z / M]])
    Bf = np.array([[1.0 / tau], [0.0], [0.0]])
    Pf = control.ss(Af, Bf, [[0.0, 1.0, 0.0]], [[0.0]])
    # controller acts on (z - z_ref) with a + sign: loop L = -C P
    C = control.tf([kp, ki], [1.0, 0.0])
    L = -C * Pf
    gm, pm, sm, wcg, wcp, wms = control.stability_margins(L)
    T = control.feedback(L, 1)
    return dict(kp=kp, ki=ki, kappa=kappa, tau=tau, k_s=k_s, p0=p0, w0=w0, g=g, Pf=Pf, L=L, T=T,
                gm=gm, pm=pm, sm=sm, wcg=wcg, wcp=wcp, cl_poles=np.sort_complex(control.poles(T)),
                heave=np.sort_complex(np.linalg.eigvals(Af[1:, 1:])))


#: measurement latencies [communication steps] checked by digital_check: 0 (Gauss-Seidel in the default
#: order) to 2 (Jacobi with either output sampling: libcosim, ecos)
LATENCIES = (0, 1, 2)


def digital_check(cp: ControllerParams, sd, sl, cd, Ts: float = 0.01, latencies=LATENCIES):
    """Margins of the sampled controller (the FMU at communication step ``Ts``) with a measurement
    latency of ``L`` steps.

    Each loop: the plant of the design (speed: the full two-state model; cushion: with the heave
    mode; slip limiter: the first-order sprocket mode G_i) discretised with a zero-order hold at
    ``Ts``; the controller as the FMU runs it: the PI integrates the held error over the step and
    the command of the end of the step is held, C(z) = kp z^-1 + ki Ts / (z - 1) (the slip limiter:
    k_slip z^-1); the latency z^-L.  Returns ``{loop: {L: {"gm", "pm", "sm", "wcg", "wcp",
    "max_pole"}}}`` (margins of L(z) from control.stability_margins, frequencies in rad/s; the
    largest |pole| of the closed loop).
    """
    import warnings
    zinv = control.tf([1.0], [1.0, 0.0], Ts)

    def pi(kp, ki):
        return kp * zinv + control.tf([ki * Ts], [1.0, -1.0], Ts)

    loops = {
        "speed": (control.c2d(control.ss(sd["Pf"]), Ts, "zoh"), pi(cp.kp_v, cp.ki_v), 1.0),
        "cushion": (control.c2d(control.ss(cd["Pf"]), Ts, "zoh"), pi(cp.kp_z, cp.ki_z), -1.0),
        "slip": (control.c2d(control.ss(control.tf([sl["G0"] * sl["a"]], [1.0, sl["a"]])), Ts, "zoh"),
                 cp.k_slip * zinv, 1.0),
    }
    out = {}
    for name, (Pd, C, sign) in loops.items():
        out[name] = {}
        for lat in latencies:
            L = sign * C * Pd
            for _ in range(lat):
                L = L * zinv
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")   # python-control falls back to its 'frd' method
                gm, pm, sm, wcg, wcp, _ = control.stability_margins(L)
            poles = control.poles(control.feedback(L, 1))
            out[name][lat] = dict(gm=float(gm), pm=float(pm), sm=float(sm), wcg=float(wcg), wcp=float(wcp),
                                  max_pole=float(np.max(np.abs(poles))))
    return out


def write_gains(sd, sl, cd) -> None:
    today = datetime.date.today().isoformat()
    text = f'''"""GENERATED by docs/control_design.py on {today} -- do not edit; rerun the script.

Design: pole placement (control.place) with integral action on reduced linear models.
  speed loop   poles {P_SPEED} 1/s, M_eq dv/dt = b V - d v - R (b = {sd["b"]:.6g} N/V, d = {sd["d"]:.6g} N s/m)
               margins on the full 2-state model: GM = {sd["gm"]:.4g}, PM = {sd["pm"]:.4g} deg at {sd["wcp"]:.4g} rad/s, SM = {sd["sm"]:.4g}
  slip limiter static loop gain {G_LOOP_SLIP} at i_ref = {sl["i_ref"]:.6g} (G_i(0) = {sl["G0"]:.6g} 1/V)
  cushion loop poles {P_CUSHION} 1/s, dz = -g dw_fan (g = {cd["g"]:.6g} m s/rad), fan lag {cd["tau"]} s
               margins on the full model with heave: GM = {cd["gm"]:.4g} at {cd["wcg"]:.4g} rad/s, PM = {cd["pm"]:.4g} deg at {cd["wcp"]:.4g} rad/s, SM = {cd["sm"]:.4g}
"""
KP_V = {sd["kp"]!r}
KI_V = {sd["ki"]!r}
K_SLIP = {sl["k_slip"]!r}
KP_Z = {cd["kp"]!r}
KI_Z = {cd["ki"]!r}
P_SPEED = {P_SPEED!r}
P_CUSHION = {P_CUSHION!r}
G_LOOP_SLIP = {G_LOOP_SLIP!r}
'''
    GAINS.write_text(text)


def figures(sd, cd) -> None:
    FIGS.mkdir(parents=True, exist_ok=True)
    for name, d, unit, title in (("speed", sd, "m/s", "speed loop (full 2-state model)"),
                                 ("cushion", cd, "m", "cushion loop (with heave mode)")):
        t = np.linspace(0, 6, 1201)
        resp = control.step_response(d["T"], t)
        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.plot(resp.time, np.squeeze(resp.outputs))
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"response to a unit reference step [{unit}/{unit}]")
        ax.set_title(f"Step response, {title}")
        ax.grid(True)
        fig.tight_layout()
        fig.savefig(FIGS / f"{name}_step.png", dpi=110)
        plt.close(fig)
        w = np.logspace(-2, 3, 500)
        mag, phase, om = control.frequency_response(d["L"], w)
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
        a1.semilogx(om, 20 * np.log10(np.abs(np.squeeze(mag))))
        a1.set_ylabel("|L| [dB]")
        a1.grid(True, which="both")
        a1.set_title(f"Loop transfer, {title}: PM = {d['pm']:.1f} deg")
        a2.semilogx(om, np.degrees(np.unwrap(np.squeeze(phase))))
        a2.set_ylabel("phase [deg]")
        a2.set_xlabel("omega [rad/s]")
        a2.grid(True, which="both")
        fig.tight_layout()
        fig.savefig(FIGS / f"{name}_bode.png", dpi=110)
        plt.close(fig)


def main() -> None:
    cp = ControllerParams()
    sd = speed_design(cp)
    sl = slip_design(cp, sd)
    cd = cushion_design(cp)
    write_gains(sd, sl, cd)
    figures(sd, cd)
    print(f"speed:   kp_v = {sd['kp']:.6g} V s/m, ki_v = {sd['ki']:.6g} V/m; operating slip i0 = {sd['i0']:.5f}, "
          f"V0 = {sd['V0']:.3f} V; full-model CL poles {sd['cl_poles']}; GM {sd['gm']:.4g} PM {sd['pm']:.4g} deg "
          f"SM {sd['sm']:.4g} wc {sd['wcp']:.4g} rad/s")
    print(f"slip:    k_slip = {sl['k_slip']:.6g} V; i_ref = {sl['i_ref']:.5f}; slip mode pole -{sl['a']:.4g} 1/s; "
          f"GM {sl['gm']} PM {sl['pm']:.4g}; sampled (10 ms) CL pole {sl['z_cl_10ms']}")
    print(f"cushion: kp_z = {cd['kp']:.6g} rad/s/m, ki_z = {cd['ki']:.6g} rad/s2/m; kappa = {cd['kappa']:.5g} Pa s2, "
          f"p0 = {cd['p0']:.1f} Pa, w0 = {cd['w0']:.1f} rad/s, k_s = {cd['k_s']:.0f} N/m; heave poles {cd['heave']}; "
          f"full CL poles {cd['cl_poles']}; GM {cd['gm']:.4g} at {cd['wcg']:.4g} rad/s, PM {cd['pm']:.4g} deg at {cd['wcp']:.4g} rad/s, SM {cd['sm']:.4g}")
    for loop, by_delay in digital_check(cp, sd, sl, cd).items():
        print(f"sampled {loop} (10 ms): " + "; ".join(
            f"latency {d}: GM {r['gm']:.3g} PM {r['pm']:.3g} deg SM {r['sm']:.3g} max|pole| {r['max_pole']:.4f}"
            for d, r in by_delay.items()))


if __name__ == "__main__":
    main()
