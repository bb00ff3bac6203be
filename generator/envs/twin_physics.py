"""mpe2's particle physics (``mpe2._mpe_utils.core.World.step``), vectorised over B worlds.

Every function works on batched float64 arrays: positions and velocities ``(B, N, 2)``. The arithmetic is
written in the same order as mpe2's, operation by operation, because the twin must agree with mpe2 bit for
bit over whole episodes: contact dynamics are chaotic enough that a last-bit difference in one step grows
into a visible one a few steps later.

One step of mpe2's world, for every movable entity i (landmarks are static and collide with nothing in
both scenarios the twin supports, so only agents move and only agents touch):

    u_i     = s * (a_i[2] - a_i[1], a_i[4] - a_i[3])           continuous action a_i in [0, 1]^5
            = s * e_k                                           discrete action k (e = 0, -x, +x, -y, +y)
    F_i     = u_i + sum_j c_ij                                  s = 5 (mpe2's "sensitivity"; agent.accel is None)
    c_ij    = C * (p_i - p_j) / d_ij * k * log(1 + exp(-(d_ij - (r_i + r_j)) / k))
    p_i'    = p_i + v_i * dt                                    position first, with the *old* velocity
    v_i'    = v_i * (1 - damping) + (F_i / m_i) * dt
    v_i'   <- v_i' / |v_i'| * v_max   if v_max is set and |v_i'| > v_max

with C = 100 (contact_force), k = 1e-3 (contact_margin), dt = 0.1, damping = 0.25, m = 1, d_ij = |p_i - p_j|.
The contact term is a softplus of the penetration, so it is never exactly zero for nearby agents: every pair
of colliding entities contributes a force on every step, tiny when they are apart.
"""

from __future__ import annotations

import numpy as np

DT = 0.1
DAMPING = 0.25
CONTACT_FORCE = 1e2
CONTACT_MARGIN = 1e-3
SENSITIVITY = 5.0  # mpe2's SimpleEnv._set_action scales u by 5.0 unless agent.accel is set (never, here)
MASS = 1.0

# Discrete action k -> unit direction, as in SimpleEnv._set_action: 0 no-op, 1 -x, 2 +x, 3 -y, 4 +y.
# mpe2 writes -1.0/+1.0 and then multiplies by 5.0; the product is exact, so the table can hold it.
DISCRETE_FORCE = SENSITIVITY * np.array(
    [[0.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]], dtype=np.float64
)


def clip_continuous(actions: np.ndarray) -> np.ndarray:
    """Continuous actions as mpe2 executes them: float32, clipped to the Box [0, 1]^5.

    The adapter hands mpe2 float32 vectors (float64 makes gymnasium's Box.contains fail and warn on every
    step), and ClipOutOfBoundsWrapper clips out-of-range ones; both are copied here so the twin and the
    adapter execute the same vector.
    """
    a = np.asarray(actions, dtype=np.float32)
    return np.clip(a, np.float32(0.0), np.float32(1.0))


def action_force(actions: np.ndarray, continuous: bool) -> np.ndarray:
    """The control force u of every agent, ``(B, N, 2)`` float64.

    Continuous: u = 5 * (a2 - a1, a4 - a3). The differences are taken in float32 (mpe2 indexes the float32
    action and adds the float32 difference into a float64 zero vector) and only then widened and scaled, so
    they are computed here in float32 too. Discrete: a table look-up of k in 0..4.
    """
    if continuous:
        a = clip_continuous(actions)
        u = np.empty(a.shape[:-1] + (2,), dtype=np.float64)
        u[..., 0] = a[..., 2] - a[..., 1]  # float32 subtraction, widened on assignment
        u[..., 1] = a[..., 4] - a[..., 3]
        u *= SENSITIVITY
        return u
    k = np.asarray(actions)
    if not np.issubdtype(k.dtype, np.integer):
        raise TypeError(f"discrete actions must be integers 0..4, got dtype {k.dtype}")
    if k.size and (k.min() < 0 or k.max() > 4):
        raise ValueError("discrete actions must be in 0..4")
    return DISCRETE_FORCE[k]


class ContactPairs:
    """The colliding pairs of n agents, in mpe2's loop order, and how to add their forces in that order.

    mpe2 loops ``for a: for b > a`` over the entities and accumulates ``p_force[a] = f_a + p_force[a]``,
    ``p_force[b] = -f + p_force[b]``. Floating-point addition is not associative, so agent i must receive
    its contributions in the same order: first the pairs (j, i) for j < i (as their second member, with
    -f), then the pairs (i, b) for b > i (as the first member, with +f). ``slot_pair[i, s]`` and
    ``slot_sign[i, s]`` list them, so one vectorised add per slot s reproduces the sequential sum.
    """

    def __init__(self, n: int, size: float):
        pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
        self.first = np.array([a for a, _ in pairs], dtype=np.intp)
        self.second = np.array([b for _, b in pairs], dtype=np.intp)
        index = {pair: p for p, pair in enumerate(pairs)}
        slots = [[(index[(j, i)], -1.0) for j in range(i)] + [(index[(i, b)], 1.0) for b in range(i + 1, n)]
                 for i in range(n)]
        self.slot_pair = np.array([[p for p, _ in s] for s in slots], dtype=np.intp).reshape(n, n - 1)
        self.slot_sign = np.array([[g for _, g in s] for s in slots], dtype=np.float64).reshape(n, n - 1, 1)
        self.dist_min = size + size  # entity_a.size + entity_b.size; all agents share one size

    def distances(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """delta = p_a - p_b ``(B, P, 2)`` and d = sqrt(dx^2 + dy^2) ``(B, P)`` for every pair.

        mpe2 writes ``np.sqrt(np.sum(np.square(delta)))``; for two components numpy's sum is dx^2 + dy^2
        exactly, and np.square(x) is x * x exactly.
        """
        delta = pos[:, self.first] - pos[:, self.second]
        dx, dy = delta[..., 0], delta[..., 1]
        return delta, np.sqrt(dx * dx + dy * dy)

    def add_contact_forces(self, pos: np.ndarray, force: np.ndarray) -> np.ndarray:
        """force + contact forces, in mpe2's order (see the class docstring); returns a new array.

        c = C * delta / d * penetration, penetration = logaddexp(0, -(d - d_min) / k) * k, evaluated
        left to right as mpe2 does: ((C * delta) / d) * penetration.
        """
        if self.first.size == 0:
            return force
        delta, dist = self.distances(pos)
        k = CONTACT_MARGIN
        penetration = np.logaddexp(0.0, -(dist - self.dist_min) / k) * k
        pair_force = CONTACT_FORCE * delta / dist[..., None] * penetration[..., None]
        out = force
        for s in range(self.slot_pair.shape[1]):
            # multiplying by +-1.0 is exact, so this is f + p_force or -f + p_force as in mpe2
            out = self.slot_sign[:, s] * pair_force[:, self.slot_pair[:, s]] + out
        return out

    def collision_counts(self, pos: np.ndarray) -> np.ndarray:
        """Per agent, how many other agents it overlaps (d < r_i + r_j, mpe2's is_collision), ``(B, N)``."""
        if self.first.size == 0:
            return np.zeros(pos.shape[:2], dtype=np.float64)
        _, dist = self.distances(pos)
        hit = (dist < self.dist_min).astype(np.float64)
        return hit[:, self.slot_pair].sum(axis=-1)  # small integers: exact in any order


def integrate(pos: np.ndarray, vel: np.ndarray, force: np.ndarray, max_speed: float | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """One Euler step as mpe2's World.integrate_state; returns new (pos, vel) arrays.

    p' = p + v dt (old velocity), v' = v (1 - damping) + (F / m) dt, then the speed clip. m = 1, so F / m
    is F exactly and the division is skipped.
    """
    pos = pos + vel * DT
    vel = vel * (1 - DAMPING)
    vel = vel + force * DT
    if max_speed is not None:
        vx, vy = vel[..., 0], vel[..., 1]
        speed = np.sqrt(vx * vx + vy * vy)
        fast = speed > max_speed
        if fast.any():
            vel[fast] = vel[fast] / speed[fast][:, None] * max_speed
    return pos, vel
