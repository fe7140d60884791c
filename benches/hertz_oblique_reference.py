"""Reference curves for oblique Hertz–Mindlin impacts (issue 22), computed without planetmill.

The model is the one docs/model.md §4b states, written down again here from the physics and
integrated with scipy's adaptive DOP853 with event location at every stick/slip switch:

- normal: F_n = 4/3 Y* sqrt(R*) delta^(3/2), no dashpot (an elastic impact, e_n = 1), or with
  the dashpots of docs/model.md §4b for a restitution e < 1 (`rebound`'s `a`, `mode`);
- tangential: an incremental spring dF_t/dt = -k_t v_c with Mindlin's no-slip tangent stiffness
  k_t = 8 G* sqrt(R* delta), capped at |F_t| <= mu F_n (Coulomb). On the cap the force follows
  the cap (F_t = s mu F_n); it leaves the cap when the elastic increment would shrink |F_t|
  faster than the cap shrinks, which is the limit dt -> 0 of "increment, then clip";
- the sphere (I = K m R^2, K = 2/5 for a solid one) translates and rotates rigidly, so the
  contact point's tangential velocity v_c = v_x - R omega changes at (1 + 1/K) F_t / m (with
  the contact point at R, the textbook case, or at R - delta/2 as planetmill: `lam`).

Units: delta_0 = (m* v_n^2 / (Y* sqrt(R*)))^(2/5), force m* v_n^2 / delta_0, time delta_0 / v_n.
With x = delta / delta_0, g = F_t / (mu F_0) and w = kappa v_c / (mu v_n), kappa = 4 G* / Y*:

    x'' = -4/3 x^(3/2),  w' = 2 chi g,  g' = -2 sqrt(x) w (stick) or g = s 4/3 x^(3/2) (slip),

so the rebound depends on chi = kappa (1 + 1/K) / 2 alone (for like materials kappa =
2 (1 - nu) / (2 - nu) and chi is Maw, Barber & Fawcett's (1 - nu)(1 + 1/K) / (2 - nu)), and
on the impact's Psi1 = w(0) = kappa v_c / (mu v_n). Psi2 = w at separation. The contact starts
sliding iff Psi1 > 1 (|w| > x': the stick increment outruns the cap from the first instant).

A sphere-sphere impact of like spheres has m* = m/2 in the normal and the tangential
compliance of two contact points, 2 (1 + 1/K) / m: the same equations, the same curve.

Run (writes the table the Rust test `tests/integration/hertz_oblique.rs` reads):

    python benches/hertz_oblique_reference.py --csv tests/data/hertz_oblique_reference.csv

Without --csv it prints the table and its self-checks (gross sliding against the closed form
Psi2 = Psi1 - 4 chi, and the table at a 100x looser tolerance).
"""

from __future__ import annotations

import argparse
import math
import sys

from scipy.integrate import solve_ivp

K_SOLID = 0.4  # I / (m R^2) of a solid sphere


def y_eff(e1: float, nu1: float, e2: float, nu2: float) -> float:
    """Effective Young's modulus Y*: 1 / Y* = sum (1 - nu^2) / E (Hertz)."""
    return 1.0 / ((1 - nu1**2) / e1 + (1 - nu2**2) / e2)


def g_eff(e1: float, nu1: float, e2: float, nu2: float) -> float:
    """Effective shear modulus G*: 1 / G* = sum (2 - nu) / G, G = E / (2 (1 + nu)) (Mindlin)."""
    return 1.0 / (2 * (2 - nu1) * (1 + nu1) / e1 + 2 * (2 - nu2) * (1 + nu2) / e2)


def damping_for(e: float) -> float:
    """The normal dashpot coefficient a of c_n = a sqrt(m* k_n) (k_n = F_n / delta, the secant)
    whose head-on impact rebounds at `e`, the dashpot allowed to pull (dashpot modes 0 and 2): in
    these units x'' = -4/3 x^(3/2) - a sqrt(4/3) x^(1/4) x', and e = -x' where x returns to 0.
    Found by bisection (e falls as a grows)."""
    def restitution(a: float) -> float:
        def rhs(_t, y):
            x = max(y[0], 0.0)
            return [y[1], -4.0 / 3.0 * x**1.5 - a * math.sqrt(4.0 / 3.0) * x**0.25 * y[1]]

        def separated(_t, y):
            return y[0]

        separated.terminal, separated.direction = True, -1
        sol = solve_ivp(rhs, (0.0, 50.0), [0.0, 1.0], method="DOP853", rtol=1e-12, atol=1e-14, events=separated)
        return -sol.y_events[0][0][1] if sol.t_events[0].size else 0.0  # not parted: e = 0

    lo, hi = 0.0, 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if restitution(mid) > e else (lo, mid)
    return 0.5 * (lo + hi)


def rebound(psi1: float, kappa: float, k: float = K_SOLID, lam: float = 0.0, a: float = 0.0, mode: int = 0,
            rtol: float = 1e-11, atol: float = 1e-13) -> tuple[float, float, int]:
    """Psi2 and e_n of an impact at Psi1 > 0 (no spin before), and the number of stick/slip
    switches.

    `lam` = delta_0 / r puts the contact point at r - delta / 2 from the centre (PFC's and
    planetmill's lever arm) instead of at r: the torque is (r - delta/2) F_t and the contact
    point's velocity v_x - (r - delta/2) omega. Psi2 is read at separation (lever r).

    `a` > 0 adds the dashpots of docs/model.md §4b: c_n = a sqrt(m* k_n) and c_t = a sqrt(2/3)
    sqrt(m* k_t) (k_t = 8 G* sqrt(R* delta)); the Coulomb cap is on the spring part, mu k_n delta.
    `mode` 0: the shear dashpot acts always (on top of the capped spring); 2: not while the spring
    slides. In both the normal dashpot may pull and the contact ends at delta = 0.
    """
    cap = lambda x: 4.0 / 3.0 * max(x, 0.0) ** 1.5
    lever = lambda x: 1.0 - 0.5 * lam * max(x, 0.0)
    c_t = a * math.sqrt(4.0 * kappa / 3.0) / kappa  # g_dashpot = -c_t x^(1/4) w

    def normal(y):  # state (x, x', ...)
        x = max(y[0], 0.0)
        return -4.0 / 3.0 * x**1.5 - a * math.sqrt(4.0 / 3.0) * x**0.25 * y[1]

    def w_of(y):  # the contact point's tangential velocity, from the centre's u and the spin o
        return y[2] - lever(y[0]) * y[3]

    def dashpot(y):
        return -c_t * max(y[0], 0.0) ** 0.25 * w_of(y)

    # Stick: state (x, x', u, o, g). Slip: state (x, x', u, o), g = s cap(x). u = kappa v_x /
    # (mu v_n), o = kappa r omega / (mu v_n): u' = kappa g, o' = -(kappa / K) lever g, with g the
    # total tangential force (spring and dashpot) over mu F_0.
    def stick_rhs(_t, y):
        x = max(y[0], 0.0)
        g = y[4] + dashpot(y)
        return [y[1], normal(y), kappa * g, -kappa / k * lever(x) * g, -2 * math.sqrt(x) * w_of(y)]

    def slip_rhs(s):
        def rhs(_t, y):
            g = s * cap(y[0]) + (dashpot(y) if mode == 0 else 0.0)
            return [y[1], normal(y), kappa * g, -kappa / k * lever(y[0]) * g]
        return rhs

    def separated(_t, y):
        return y[0]

    separated.terminal, separated.direction = True, -1

    t, state = 0.0, [0.0, 1.0, psi1, 0.0]
    g = 0.0
    s = -1.0 if psi1 > 0 else 1.0  # the friction opposes v_c
    mode_now = "slip" if abs(psi1) > 1.0 else "stick"
    switches = 0
    t_end = 50.0  # the undamped contact lasts 3.2 in these units
    while True:
        if mode_now == "stick":
            def to_slip(_t, y, t0=t):  # |g| reaches the cap from below
                return abs(y[4]) - cap(y[0]) if _t > t0 + 1e-12 else -1.0

            to_slip.terminal, to_slip.direction = True, 1
            sol = solve_ivp(stick_rhs, (t, t_end), state + [g], method="DOP853", rtol=rtol, atol=atol,
                            events=[separated, to_slip])
            y = sol.y[:, -1]
            t, state, g = sol.t[-1], list(y[:4]), y[4]
            if sol.t_events[0].size:
                return state[2] - state[3], -state[1], switches
            s = math.copysign(1.0, g)
            mode_now, switches = "slip", switches + 1
        else:
            def to_stick(_t, y, s=s, t0=t):  # the stick increment falls behind the cap: -s w < x'
                return -s * w_of(y) - y[1] if _t > t0 + 1e-12 else 1.0

            to_stick.terminal, to_stick.direction = True, -1
            sol = solve_ivp(slip_rhs(s), (t, t_end), state, method="DOP853", rtol=rtol, atol=atol,
                            events=[separated, to_stick])
            y = sol.y[:, -1]
            t, state = sol.t[-1], list(y)
            if sol.t_events[0].size:
                return state[2] - state[3], -state[1], switches
            g = s * cap(state[0])
            mode_now, switches = "stick", switches + 1
        if switches > 200:
            raise RuntimeError(f"chattering at Psi1 {psi1}")


def kappa_of(e1: float, nu1: float, e2: float, nu2: float) -> float:
    """kappa = k_t / (dF_n / d delta) = 8 G* / (2 Y*)."""
    return 4 * g_eff(e1, nu1, e2, nu2) / y_eff(e1, nu1, e2, nu2)


# The test's balls: radius 10 mm, 2650 kg/m^3 (planetmill's defaults, the paper's agate balls).
R_BALL = 0.01
M_BALL = 2650.0 * 4.0 / 3.0 * math.pi * R_BALL**3


def lam_of(e1: float, nu1: float, e2: float, nu2: float, wall: bool, v_n: float) -> float:
    """delta_0 / r, delta_0 = (m* v_n^2 / (Y* sqrt(R*)))^(2/5): the lever arm's parameter."""
    m, r = (M_BALL, R_BALL) if wall else (M_BALL / 2, R_BALL / 2)
    return (m * v_n**2 / (y_eff(e1, nu1, e2, nu2) * math.sqrt(r))) ** 0.4 / R_BALL


# The cases: (name, E_ball, nu_ball, E_other, nu_other, other is a wall, v_n [m/s] or None,
# restitution e, dashpot mode). v_n None: the textbook curve (contact point at r, lam = 0);
# otherwise the lever arm r - delta/2 of the Rust test's impact at that speed
# (`tests/integration/hertz_oblique.rs`).
CASES = [
    ("like_nu030_rigid", 70e9, 0.30, 70e9, 0.30, True, None, 1.0, 0),
    ("agate_on_steel_rigid", 70e9, 0.17, 200e9, 0.30, True, None, 1.0, 0),
    ("like_nu030_wall_1ms", 70e9, 0.30, 70e9, 0.30, True, 1.0, 1.0, 0),
    ("agate_on_steel_wall_1ms", 70e9, 0.17, 200e9, 0.30, True, 1.0, 1.0, 0),
    ("like_nu030_ball_01ms", 70e9, 0.30, 70e9, 0.30, False, 0.1, 1.0, 0),
    ("like_nu030_wall_1ms_e08_mode0", 70e9, 0.30, 70e9, 0.30, True, 1.0, 0.8, 0),
    ("like_nu030_wall_1ms_e08_mode2", 70e9, 0.30, 70e9, 0.30, True, 1.0, 0.8, 2),
]
PSI1 = [0.1, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 6.0, 8.0]
# Dashpot mode 2's curve jumps at Psi1 = 1 (Psi2 0.3738 at 0.999, 0.3840 at 1.001 for nu 0.3,
# e 0.8): above 1 the contact slides from the first instant, and without its shear dashpot it
# slides on. Exactly at 1 a stepped kernel lands on either side, so mode 2 is tabled beside it.
PSI1_MODE2 = [p for p in PSI1 if p != 1.0] + [0.98, 1.02]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--csv", help="write the table here")
    args = ap.parse_args(argv)
    lines = ["# Oblique Hertz–Mindlin impacts, no-slip (incremental) tangential spring with a Coulomb cap,",
             "# solid sphere (K = 2/5), no initial spin: Psi2 (rebound contact point over the incident v_n)",
             "# against Psi1. lam = delta_0 / r (0: contact point at r; else at r - delta/2 as planetmill).",
             "# e_n: the requested restitution (dashpots of docs/model.md §4b; 1: none), mode: dashpot mode.",
             "# Made by benches/hertz_oblique_reference.py (scipy DOP853, rtol 1e-11), not by planetmill.",
             "case,kappa,chi,lam,e_n,mode,psi1,psi2,switches"]
    worst_closed, worst_tol, worst_e = 0.0, 0.0, 0.0
    for name, e1, nu1, e2, nu2, wall, v_n, e, mode in CASES:
        kappa = kappa_of(e1, nu1, e2, nu2)
        chi = 0.5 * kappa * (1 + 1 / K_SOLID)
        lam = 0.0 if v_n is None else lam_of(e1, nu1, e2, nu2, wall, v_n)
        a = 0.0 if e == 1.0 else damping_for(e)
        for psi1 in sorted(PSI1_MODE2 if mode == 2 else PSI1):
            psi2, e_real, switches = rebound(psi1, kappa, lam=lam, a=a, mode=mode)
            loose, _, _ = rebound(psi1, kappa, lam=lam, a=a, mode=mode, rtol=1e-9, atol=1e-11)
            worst_tol = max(worst_tol, abs(loose - psi2))
            worst_e = max(worst_e, abs(e_real - e))
            if psi1 >= 2 * chi * (1 + e) - 1 and lam == 0.0 and (e == 1.0 or mode == 2):
                worst_closed = max(worst_closed, abs(psi2 - (psi1 - 2 * chi * (1 + e))))
            lines.append(f"{name},{kappa:.12f},{chi:.12f},{lam:.9e},{e},{mode},{psi1:.4f},{psi2:.10f},{switches}")
    text = "\n".join(lines) + "\n"
    if args.csv:
        with open(args.csv, "w") as f:
            f.write(text)
    else:
        sys.stdout.write(text)
    print(f"# gross sliding vs Psi2 = Psi1 - 2 chi (1 + e): worst |error| {worst_closed:.2e}", file=sys.stderr)
    print(f"# realised e_n vs requested: worst |error| {worst_e:.2e}", file=sys.stderr)
    print(f"# rtol 1e-9 vs 1e-11: worst |difference| {worst_tol:.2e}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
