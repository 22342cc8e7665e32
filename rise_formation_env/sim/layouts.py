"""Packed array layouts, each generated from one field table.

A :class:`Layout` is built from a table of ``(name, size, unit, doc)`` rows;
it gives every field its offset (``layout.at.NAME``: an ``int``, so a numba
kernel reading ``SC.at.DT`` sees a compile-time constant), its slice
(``layout.slice("name")``) and the total width (``layout.n``). Adding a field is
one row in the table; every index follows.

The layouts of the environment kernel (:mod:`.step_kernel`):

* :data:`SC`: scalars shared by the batch (``sc``, ``(SC.n,)``);
* :data:`P`: per-robot parameters (``P``, ``(E, N, P.n)``);
* :data:`EV`: per-environment scalars (``ev``, ``(E, EV.n)``);
* :data:`CIRC`: circle obstacles (``circ``, ``(E, M, CIRC.n)``);
* :data:`WORK`: per-robot work columns of one step (``work``, ``(E, N, WORK.n)``);
* :data:`OBS`: the observation (``(E, N, OBS.n)``; :data:`OBSERVATION_FIELDS`;
  optional fields appended by :func:`observation_layout`);
* :data:`FR`, :data:`BR`: per-robot float / bool outputs of a step (``(FR.n, E, N)``, ``(BR.n, E, N)``).
"""

from __future__ import annotations

from collections import namedtuple
from typing import Callable, Iterable

__all__ = ["Layout", "SC", "P", "EV", "CIRC", "WORK", "OBS", "FR", "BR", "OBSERVATION_FIELDS",
           "OPTIONAL_OBSERVATION_FIELDS", "observation_layout"]

Field = tuple[str, int, str, str]


class Layout:
    """Offsets of the fields of one packed axis, from a ``(name, size, unit, doc)`` table.

    Attributes:
        name: what the axis is (for messages).
        fields: the table, in order.
        at: a namedtuple ``NAME -> offset`` (upper-case names; ints, numba constants).
        n: total width (sum of the sizes).
    """

    def __init__(self, name: str, fields: Iterable[Field]):
        self.name = name
        self.fields: tuple[Field, ...] = tuple((str(f), int(s), str(u), str(d)) for f, s, u, d in fields)
        names = [f[0] for f in self.fields]
        if len(set(names)) != len(names):
            raise ValueError(f"layout {name}: duplicate field names in {names}")
        if any(s < 1 for _, s, _, _ in self.fields):
            raise ValueError(f"layout {name}: every field has size >= 1")
        offsets, k = {}, 0
        for f, s, _, _ in self.fields:
            offsets[f] = k
            k += s
        self._offsets = offsets
        self.n = k
        self.at = namedtuple(f"{name}_offsets", [f.upper() for f in names])(*offsets.values())

    def constants(self, prefix: str) -> dict[str, int]:
        """``{prefix + NAME: offset}`` of every field (upper-case names): module-level integer
        constants for kernels that index with globals (``globals().update(...)``)."""
        return {prefix + f.upper(): k for f, k in self._offsets.items()}

    def offset(self, field: str) -> int:
        """Offset of ``field`` (a ``KeyError`` naming the allowed fields otherwise)."""
        try:
            return self._offsets[field]
        except KeyError:
            raise KeyError(f"layout {self.name}: no field {field!r}; fields: {list(self._offsets)}") from None

    def slice(self, field: str) -> slice:
        """``slice(offset, offset + size)`` of ``field``."""
        k = self.offset(field)
        return slice(k, k + self.size(field))

    def size(self, field: str) -> int:
        return next(s for f, s, _, _ in self.fields if f == field)

    def slices(self) -> dict[str, slice]:
        """``name -> slice`` of every field, in order."""
        return {f: self.slice(f) for f, _, _, _ in self.fields}

    def names(self) -> tuple[str, ...]:
        return tuple(f for f, _, _, _ in self.fields)

    def extended(self, name: str, extra: Iterable[Field]) -> "Layout":
        """This layout with ``extra`` fields appended (the existing offsets unchanged)."""
        return Layout(name, self.fields + tuple(extra))

    def __reduce__(self):  # pickles by its table (``at`` is a namedtuple of a class made here)
        return (Layout, (self.name, self.fields))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Layout) and (self.name, self.fields) == (other.name, other.fields)

    def __hash__(self) -> int:
        return hash((self.name, self.fields))

    def __repr__(self) -> str:
        return f"Layout({self.name!r}, n={self.n}, fields={list(self.names())})"


SC = Layout("sc", (
    ("dt", 1, "s", "physics step"),
    ("substeps", 1, "", "physics steps per control sample"),
    ("tau_max", 1, "N m", "wheel-torque limit"),
    ("velmode", 1, "", "1: actions are (v_c, omega_c) through the PI inner loop; 0: torques"),
    ("kp", 1, "1/s", "inner-loop proportional gain"),
    ("ki", 1, "1/s^2", "inner-loop integral gain"),
    ("dist_on", 1, "", "1: disturbance torques tau_d drawn per control sample"),
    ("dist_std", 1, "N m", "standard deviation of tau_d"),
    ("noise_on", 1, "", "1: sensor noise"),
    ("nv", 1, "m/s, rad/s", "velocity noise standard deviation"),
    ("ns", 1, "m", "separation noise standard deviation"),
    ("nb", 1, "rad", "bearing noise standard deviation"),
    ("body_r", 1, "m", "body disc radius"),
    ("body_off", 1, "m", "disc centre behind the front point"),
    ("robots_obs", 1, "", "1: other robots count as obstacles for s_j"),
    ("range", 1, "m", "obstacle sensing range"),
    ("min_dist", 1, "m", "smallest reported s_j"),
    ("wf", 1, "", "reward weight of the formation error"),
    ("we", 1, "", "reward weight of the effort"),
    ("wc", 1, "", "reward weight of a collision"),
    ("max_v", 1, "m/s", "divergence limit on |v|"),
    ("max_w", 1, "rad/s", "divergence limit on |omega|"),
    ("on_coll", 1, "", "1: a collision terminates the episode"),
    ("max_cycles", 1, "", "control samples per episode"),
    ("high", 2, "action units", "action-space bounds (symmetric)"),
    ("ref_w", 1, "rad/s", "constant reference turn rate"),
    ("amp", 1, "rad/s", "sinusoidal turn-rate amplitude"),
    ("period", 1, "s", "sinusoid period"),
    ("phase", 1, "rad", "sinusoid phase"),
    ("tau_max_sq", 1, "N^2 m^2", "tau_max^2 (effort normaliser)"),
    # the torque inner loop of velocity mode (action.inner_loop; tracking_laws.torque_inner_step)
    ("inner", 1, "", "velocity-mode inner loop: 0 PI, 1 NN/RISE, 2 NN [15], 3 computed torque (INNER_LOOP_CODES)"),
    ("in_nh", 1, "", "N_h of the inner loop's NN"),
    ("in_v", 1, "", "InnerState offsets: V"),
    ("in_rise", 1, "", "InnerState offsets: RISE integral"),
    ("in_ec0", 1, "", "InnerState offsets: e_c(0)"),
    ("in_sig", 1, "", "InnerState offsets: sigma scratch"),
    ("in_wdot", 1, "", "InnerState offsets: W_dot scratch"),
    ("in_x", 1, "", "InnerState offsets: NN input scratch"),
    ("in_ks", 1, "", "k_s of the followers"),
    ("in_leader_ks", 1, "", "k_s of the formation root"),
    ("in_f", 1, "", "F of the tuning law (31)"),
    ("in_sigma_mod", 1, "", "sigma-modification of (31)"),
    ("in_kappa_e", 1, "", "e-modification of (31)"),
    ("in_antiwindup", 1, "", "1: hold the RISE integral and W while a wheel torque exceeds tau_max"),
    ("in_beta2", 1, "", "beta2 of (21)"),
    ("in_kbeta", 1, "", "K_beta of (30)"),
    ("in_kw", 1, "", "K_W of (30)"),
    ("in_ke", 1, "", "K_e of (30)"),
    ("in_kwe", 1, "", "K_We of (30)"),
    ("in_kec", 1, "", "K_ec of (30)"),
    ("in_alpha0", 1, "", "alpha0"),
    ("in_alpha_printed", 1, "", "1: alpha(t) of Section IV; 0: alpha0"),
    ("in_wterm_wdot", 1, "", "1: the alpha formula's ||W_dot||; 0: ||W||"),
    ("in_has_b1max", 1, "", "1: beta1 bounded by in_b1max"),
    ("in_b1max", 1, "", "bound of beta1"),
    ("in_has_phi", 1, "", "1: boundary layer sat(e_c / phi) in (21)"),
    ("in_phi", 1, "", "boundary layer phi"),
    ("in_kct", 1, "1/s", "K_ct of computed torque"),
))

P = Layout("P", (
    ("m", 1, "kg", "mass"),
    ("m22", 1, "kg m^2", "second diagonal entry of Mbar"),
    ("a", 1, "m", "centre-of-mass offset ahead of the axle"),
    ("d", 1, "m", "front-point distance"),
    ("R", 1, "m", "half axle length"),
    ("rw", 1, "m", "wheel radius"),
    ("mu", 4, "N, N s/m, N m, N m s", "friction coefficients mu1..mu4"),
    ("sep", 1, "m", "desired separation L_d"),
    ("brg", 1, "rad", "desired bearing Psi_d"),
    ("root", 1, "", "1 for the formation leader"),
    ("scale", 1, "m", "divergence limit on the separation error"),
))

EV = Layout("ev", (
    ("ref_v", 1, "m/s", "reference linear velocity v_r (randomisable per environment)"),
))

CIRC = Layout("circ", (
    ("centre", 2, "m", "centre at t = 0"),
    ("rad", 1, "m", "radius"),
    ("vel", 2, "m/s", "constant velocity (no path)"),
    ("has_path", 1, "", "1: moves along a polyline path"),
    ("loop", 1, "", "1: the path loops, 0: ping-pong"),
    ("npts", 1, "", "path points"),
    ("len", 1, "m", "path length"),
    ("period", 1, "m", "path parameter period (length, or twice it for ping-pong)"),
    ("speed", 1, "m/s", "speed along the path"),
))

WORK = Layout("work", (
    ("cx", 1, "m", "disc centre x"),
    ("cy", 1, "m", "disc centre y"),
    ("cos", 1, "", "cos theta"),
    ("sin", 1, "", "sin theta"),
    ("vm", 1, "m/s", "measured (noisy) v"),
    ("wm", 1, "rad/s", "measured (noisy) omega"),
    ("theta", 1, "rad", "heading (as integrated)"),
    ("thw", 1, "rad", "wrapped heading"),
    ("key", 1, "m", "sort key (sweep axis coordinate)"),
    ("rank", 1, "", "position in the sweep order"),
    ("tau", 2, "N m", "wheel torques of this sample"),
    ("edge", 1, "m", "nearest candidate edge distance (circles, walls, then robots if they count)"),
    ("edge_v", 2, "m", "vector toward that edge (direction of fastest decrease)"),
    ("clr_obs", 1, "m", "disc edge to nearest obstacle edge"),
    ("clr_rob", 1, "m", "disc edge to nearest other robot's disc edge"),
    ("z", 6, "", "standard normals of this sample: disturbance pair, velocity-noise pair, (L, Psi)-noise pair"),
    ("sep", 1, "m", "true separation L_ij to own leader (eq. 6); 0 for the root"),
    ("brg", 1, "rad", "true bearing Psi_ij to own leader; 0 for the root"),
    ("sensed", 2, "m, rad", "sensed obstacle reading (s_j, theta_js)"),
))

#: ``(name, size, unit, description)`` of every observation field, in order.
OBSERVATION_FIELDS: tuple[Field, ...] = (
    ("separation", 1, "m", "noisy separation L_ij to own leader (eq. 6); 0 for the root"),
    ("bearing", 1, "rad", "noisy bearing Psi_ij to own leader; 0 for the root"),
    ("separation_d", 1, "m", "desired separation L_ijd"),
    ("bearing_d", 1, "rad", "desired bearing Psi_ijd"),
    ("v", 1, "m/s", "own linear velocity (noisy)"),
    ("omega", 1, "rad/s", "own angular velocity (noisy)"),
    ("theta", 1, "rad", "own heading, wrapped to [-pi, pi]"),
    ("leader_v", 1, "m/s", "leader's broadcast linear velocity (its noisy measurement); 0 for the root"),
    ("leader_omega", 1, "rad/s", "leader's broadcast angular velocity; 0 for the root"),
    ("leader_theta", 1, "rad", "leader's broadcast heading; own heading for the root"),
    ("leader_tau", 2, "N m", "leader's last wheel torques (tau_R, tau_L), one sample late"),
    ("obstacle_distance", 1, "m", "s_j: disc centre to nearest obstacle edge (robots count)"),
    ("obstacle_angle", 1, "rad", "theta_js: bearing of that edge point from own heading"),
    ("ref_error", 3, "m, m, rad", "root only: e_i of eq. (32) w.r.t. the virtual reference"),
    ("ref_velocity", 2, "m/s, rad/s", "(v_r, omega_r) of the virtual reference"),
    ("ref_acceleration", 2, "m/s^2, rad/s^2", "(dv_r/dt, domega_r/dt)"),
    ("ref_jerk", 2, "m/s^3, rad/s^3", "(d2v_r/dt2, d2omega_r/dt2)"),
    ("is_root", 1, "", "1 for the formation leader, else 0"),
)

#: the always-present observation fields (offsets are numba constants: ``OBS.at.SEPARATION``...).
OBS = Layout("obs", OBSERVATION_FIELDS)

#: Optional observation fields, appended after :data:`OBS` in this order when enabled:
#: ``(name, size(config) -> int, enabled(config) -> bool, unit, doc)``. See :func:`observation_layout`.
OPTIONAL_OBSERVATION_FIELDS: list[tuple[str, Callable, Callable, str, str]] = []

#: ``obstacles.sensing: k_nearest`` (:mod:`.knn_sensing`): ``(name, size per slot, unit, doc)``;
#: each field has ``size per slot * obstacles.k`` columns. Obstacles (circles, walls) and the other
#: robots are separate channels, nearest first.
KNN_FIELDS: tuple[tuple[str, int, str, str], ...] = tuple(
    row
    for ch, what in (("obstacles", "obstacle (circle/wall) edge points"), ("robots", "other robots' discs"))
    for row in (
        (f"near_{ch}_position", 2, "m",
         f"k nearest {what}: (x, y) per slot in own body axes from own disc centre, nearest first; "
         f"empty slot (sensing_range, 0)"),
        (f"near_{ch}_velocity", 2, "m/s",
         "their velocity minus own disc centre's velocity, in own body axes; empty slot (0, 0)"),
        (f"near_{ch}_valid", 1, "", "1 = sensed (edge within sensing_range), 0 = empty slot"),
    )
)


def _knn_enabled(config) -> bool:
    return config.obstacles.sensing == "k_nearest"


OPTIONAL_OBSERVATION_FIELDS += [
    (name, (lambda c, w=per_slot: w * c.obstacles.k), _knn_enabled, unit, doc)
    for name, per_slot, unit, doc in KNN_FIELDS
]

FR = Layout("fr", (
    ("separation_error", 1, "m", "L_d - L (0 for the root)"),
    ("bearing_error", 1, "rad", "wrap(Psi_d - Psi) (0 for the root)"),
    ("clearance_obstacles", 1, "m", "disc edge to nearest obstacle edge (inf: none)"),
    ("clearance_robots", 1, "m", "disc edge to nearest other robot's disc edge (inf: none)"),
    ("reward_formation", 1, "", "-w_f * formation error"),
    ("reward_effort", 1, "", "-w_e * |tau|^2 / tau_max^2"),
    ("reward_collision", 1, "", "-w_c * collision"),
))

BR = Layout("br", (
    ("collision", 1, "", "the disc touches an obstacle or another robot"),
    ("saturated", 1, "", "a wheel torque hit tau_max during the sample"),
))

def observation_layout(config=None) -> Layout:
    """The observation layout of a scenario: :data:`OBS`, then the enabled optional fields.

    ``config=None`` (or no optional field enabled): :data:`OBS` itself. The
    base offsets never move; an optional field's offset is
    ``layout.offset(name)`` (a run-time value: pass it to a kernel in its
    parameters).
    """
    if config is None:
        return OBS
    extra = [(name, int(size(config)), unit, doc)
             for name, size, enabled, unit, doc in OPTIONAL_OBSERVATION_FIELDS if enabled(config)]
    return OBS.extended("obs", extra) if extra else OBS
