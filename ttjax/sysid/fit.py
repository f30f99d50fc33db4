"""Robust Levenberg-Marquardt for many trajectories that share a few physical parameters.

Each trajectory i has its own quantities phi_i (initial state, latents) and all
share theta. Given theta the trajectories are independent, so the normal
equations are solved by the Schur complement on theta with every per-trajectory
block vmapped; Huber weights make it robust, and masks (not recompiles) choose
which parameters are free, which trajectories inform theta (cross-validation
folds) and which points are seen (forecast: early part only).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

HUBER_SCALE = 2.0       # Huber threshold in units of the noise floor (3-D distance)
LAMBDA_INIT = 1e-3
LAMBDA_UP, LAMBDA_DOWN = 10.0, 0.3
LAMBDA_MAX = 1e7
TANGENT_BLOCK = 6       # free-parameter counts are rounded up to this: few distinct compiles
CHUNK_ROWS = 16         # rows per compiled call (small: finished rows leave the batch, little padding)
POINT_BUCKET = 32       # the point axis is padded to a multiple of this: data sets of other lengths
                        # (missing frames, other rates) reuse the compiled kernels of one process


@dataclasses.dataclass
class FitResult:
    """shared (N, q) (the same row for all trajectories when theta was fitted jointly),
    local (N, p); cost (N,) robust cost per trajectory; shared_cov (q, q) and local_sd
    (N, p) from the Gauss-Newton Hessian scaled by the residual variance; iterations;
    n_nonfinite: trajectories whose physics went NaN at the optimum (excluded, counted)."""

    shared: np.ndarray
    local: np.ndarray
    cost: np.ndarray
    shared_cov: np.ndarray
    local_sd: np.ndarray
    iterations: int
    n_nonfinite: int


def _clip(x, a, b):
    return x if a is None else np.clip(x, a, b)


def _finite(c):
    return np.where(np.isfinite(c), c, np.inf)


@dataclasses.dataclass(frozen=True, eq=False)
class _LMBatch:
    """The constants of one Fitter.fit call (per row R, per problem G)."""

    rows: int
    group: np.ndarray           # (R,) problem of each row
    n_groups: int
    free_shared: np.ndarray     # (G, q)
    free_local: np.ndarray      # (G, p)
    coupled: np.ndarray         # (G,) problems with a free theta
    informs: np.ndarray         # (R,) rows whose points estimate their problem's theta
    w: np.ndarray               # (R, L) point weights
    data: dict
    basis: np.ndarray
    scale: np.float32           # Huber scale
    fs_rows: np.ndarray         # (R, q) float32
    fl_rows: np.ndarray         # (R, p) float32
    fl_np: np.ndarray           # (R, p) float64
    prior_mean: np.ndarray      # (R, p)
    prior_prec: np.ndarray      # (R, p, p)
    lo: np.ndarray | None
    hi: np.ndarray | None
    local_lo: np.ndarray | None
    local_hi: np.ndarray | None
    tolerance: float


@dataclasses.dataclass(frozen=True, eq=False)
class _LMState:
    """The LM iterate: values, per-trajectory cost, damping, convergence."""

    shared: np.ndarray          # (G, q)
    local: np.ndarray           # (R, p)
    cost: np.ndarray            # (R,)
    lam_s: np.ndarray           # (G,) float32
    lam_l: np.ndarray           # (R,) float32
    row_done: np.ndarray        # (R,) bool
    group_done: np.ndarray      # (G,) bool


def _huber(dist, scale):
    c = HUBER_SCALE * scale
    cost = jnp.where(dist <= c, 0.5 * dist ** 2, c * dist - 0.5 * c ** 2)
    weight = jnp.where(dist <= c, 1.0, c / jnp.maximum(dist, 1e-12))
    return cost, weight


class Fitter:
    """Compiled linearisation and cost of one residual function, and the LM driver over them.

    residual_fn(shared (q,), local (p,), data_i) -> (L, 3) predicted minus measured
    positions (m) of one trajectory; `data` is a pytree with a leading trajectory axis.
    """

    def __init__(self, residual_fn: Callable, n_shared: int, n_local: int, chunk_rows: int = CHUNK_ROWS):
        self.q, self.p = n_shared, n_local
        self.chunk_rows = chunk_rows
        # Each call's rows are sharded over the host's CPU devices, also where JAX's default device is a
        # GPU (the isr2 loop's identification step beside its training): the kernels are small and
        # latency-bound, and the same CPU programs give the same bits on every host (use_cpu_cores).
        self.devices = jax.local_devices(backend="cpu")

        def per_traj(shared, local, data_i, w_i, basis, scale):
            z = jnp.concatenate([shared, local])
            q = shared.shape[0]

            def flat(zz):
                return residual_fn(zz[:q], zz[q:], data_i)

            r, jac_red = jax.vmap(lambda e: jax.jvp(flat, (z,), (e,)), out_axes=(None, -1))(basis)
            dist = jnp.sqrt(jnp.sum(r ** 2, -1) + 1e-18)
            cost, hw = _huber(dist, scale)
            good = jnp.isfinite(dist)
            wt = jnp.where(good, w_i * hw, 0.0)
            r = jnp.where(good[:, None], r, 0.0)
            jac_red = jnp.where(good[:, None, None], jac_red, 0.0)
            jw = jac_red * wt[:, None, None]
            h_red = jnp.einsum("lka,lkb->ab", jw, jac_red)
            g_red = jnp.einsum("lka,lk->a", jw, r)
            # Back to the full parameter vector: frozen parameters get zero rows/columns.
            hess = basis.T @ h_red @ basis
            grad = basis.T @ g_red
            bad = jnp.any((~good) & (w_i > 0))
            return hess, grad, jnp.where(bad, jnp.inf, jnp.sum(jnp.where(good, w_i * cost, 0.0)))

        def residuals(shared, local, data_i):
            return residual_fn(shared, local, data_i)

        self._linearize_chunk = jax.jit(jax.vmap(per_traj, in_axes=(0, 0, 0, 0, 0, None)))
        self._residuals_chunk = jax.jit(jax.vmap(residuals, in_axes=(0, 0, 0)))
        self._solve = _solve

    # Rows go through in fixed-size chunks: one compiled shape serves every batch of problems.
    # Where JAX has several CPU devices (sysid asks for one per core), each call takes one chunk
    # per device, its row axis sharded over them: one SPMD program, compiled once for all the
    # devices (a program per device compiled each kernel once per device: twice the compile time
    # of a cold run on 2 cores), whose per-device parts run side by side, each a small, mostly
    # single-threaded XLA program.
    def _shardings(self):
        devices = tuple(self.devices)
        if getattr(self, "_mesh_devices", None) != devices:
            mesh = Mesh(np.array(devices), ("rows",))
            self._mesh_devices = devices
            self._row_sharding = NamedSharding(mesh, PartitionSpec("rows"))
            self._replicated = NamedSharding(mesh, PartitionSpec())
        return self._row_sharding, self._replicated

    def _chunked(self, fn, *args, static=()):
        # Host arrays in, host arrays out: only the fixed-shape chunk kernels run on a device
        # (an eager jnp gather, pad or concatenate compiles anew for every row count it meets).
        rows_sharding, replicated = self._shardings()
        rows = args[0].shape[0]
        block = self.chunk_rows * len(self.devices)
        pad = (-rows) % block

        def padded_np(x):
            x = np.asarray(x)
            return np.concatenate([x, np.repeat(x[-1:], pad, axis=0)]) if pad else x
        args = [jax.tree.map(padded_np, a) for a in args]
        static = jax.device_put(list(static), replicated)
        outs = []
        for start in range(0, rows + pad, block):
            part = [jax.tree.map(lambda x: x[start:start + block], a) for a in args]
            outs.append(fn(*jax.device_put(part, rows_sharding), *static))
        return jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs])[:rows], *outs)

    @staticmethod
    def _pad_points(x, fill=None):
        """Pad axis 1 (points) up to a multiple of POINT_BUCKET: with the last value (times and
        positions, so the padded points stay finite) or with `fill` (weights: 0, unseen). Host side."""
        x = np.asarray(x)
        pad = (-x.shape[1]) % POINT_BUCKET
        if not pad:
            return x
        widths = [(0, 0), (0, pad)] + [(0, 0)] * (x.ndim - 2)
        return np.pad(x, widths, mode="edge") if fill is None else np.pad(x, widths, constant_values=fill)

    def _linearize(self, shared, local, data, w, basis, scale):
        """Hessian, gradient and cost per row. Rows go through in buckets of their own tangent
        count (free parameters rounded up to TANGENT_BLOCK): a batch where one candidate frees
        three more slots than the rest does not make every row pay for its wider tangents
        (forward mode costs ~linearly in them)."""
        data = jax.tree.map(self._pad_points, data)
        w = self._pad_points(w, 0.0)
        basis = np.asarray(basis)
        width = _tangent_width(basis.any(axis=2).sum(axis=1))
        if np.all(width == basis.shape[1]):
            return self._chunked(self._linearize_chunk, shared, local, data, w, basis, static=(scale,))
        out = None
        for k in np.unique(width):
            sel = np.flatnonzero(width == k)
            part = self._chunked(self._linearize_chunk, shared[sel], local[sel], jax.tree.map(lambda x: x[sel], data),
                                 w[sel], basis[sel, :k], static=(scale,))
            if out is None:
                out = [np.zeros((len(width),) + np.shape(x)[1:], np.asarray(x).dtype) for x in part]
            for o, x in zip(out, part):
                o[sel] = x
        return tuple(out)

    def _cost(self, shared, local, data, w, scale):
        """Robust cost per row from the residuals (inf where a counted point went NaN)."""
        r = np.asarray(self._residuals(shared, local, data), np.float64)
        w = np.asarray(w)
        dist = np.sqrt(np.sum(r ** 2, -1) + 1e-18)
        c = HUBER_SCALE * float(scale)
        with np.errstate(invalid="ignore"):
            cost = np.where(dist <= c, 0.5 * dist ** 2, c * dist - 0.5 * c ** 2)
        bad = np.any(~np.isfinite(dist) & (w > 0), axis=1)
        return np.where(bad, np.inf, np.sum(np.where(np.isfinite(dist), w * cost, 0.0), axis=1))

    def _residuals(self, shared, local, data):
        n_points = jax.tree.leaves(data)[0].shape[1]
        out = self._chunked(self._residuals_chunk, shared, local, jax.tree.map(self._pad_points, data))
        return out[:, :n_points]

    def residuals(self, shared, local, data) -> np.ndarray:
        """(N, L, 3) residuals; `shared` (q,) or (N, q)."""
        shared = np.broadcast_to(np.asarray(shared, np.float32), (local.shape[0], self.q))
        return np.asarray(self._residuals(shared, np.asarray(local, np.float32), data))

    def fit(self, shared0, local0, data, free_shared, free_local, informs_shared, point_weight,
            noise_floor_m: float, *, group=None, lo=None, hi=None, local_lo=None, local_hi=None,
            max_iterations: int = 30, tolerance: float = 1e-4, local_prior=None,
            uncertainties: bool = True) -> FitResult:
        """Robust LM for G independent problems at once, each over its rows (trajectories).

        shared0 (G, q) or (q,); local0 (R, p); data: pytree with a leading row axis R;
        group (R,) int: the problem of each row (default all 0); free_shared (G, q) / (q,),
        free_local (G, p) / (p,): which parameters move in each problem. informs_shared (R,):
        1 for rows whose points estimate their problem's theta, 0 for rows held out (fitted
        given theta). A problem with no free theta fits each row on its own. point_weight
        (R, L): 0 for points the fit must not see. lo/hi bound theta, local_lo/hi phi.
        uncertainties: False skips the final linearisation (shared_cov, local_sd come back zero).
        local_prior: optional (mean (R, p), precision (R, p, p)) Gaussian prior on each row's own
        quantities, in units of the robust cost (1/m^2 per unit^2): it pins directions the seen
        points cannot (spin about the velocity axis before any bounce).
        """
        b, shared, local = self._batch(shared0, local0, data, free_shared, free_local, informs_shared,
                                       point_weight, noise_floor_m, group, local_prior,
                                       (lo, hi, local_lo, local_hi), tolerance)
        st = _LMState(shared, local, self._total_cost(b, shared, local),
                      np.full(b.n_groups, LAMBDA_INIT, np.float32), np.full(b.rows, LAMBDA_INIT, np.float32),
                      # Convergence is tracked per row (rows of problems without free theta) and per problem
                      # (with free theta: its rows move together); finished rows leave the batch, so the few
                      # slow ones get every iteration without the cost of relinearising the rest.
                      np.zeros(b.rows, bool), ~np.bincount(b.group, minlength=b.n_groups).astype(bool))
        it = 0
        for it in range(1, max_iterations + 1):
            nxt = self._lm_iteration(b, st)
            if nxt is None:
                break
            st = nxt
        shared, local, cost = st.shared, st.local, st.cost
        good = np.isfinite(cost)
        if not uncertainties:
            return FitResult(shared, local, cost, np.zeros((b.n_groups, self.q, self.q)), np.zeros_like(local), it,
                             int((~good).sum()))
        shared_cov, local_sd = self._uncertainties(b, shared, local, cost, point_weight)
        return FitResult(shared, local, cost, shared_cov, local_sd, it, int((~good).sum()))

    def _batch(self, shared0, local0, data, free_shared, free_local, informs_shared, point_weight,
               noise_floor_m, group, local_prior, bounds, tolerance):
        """The fit's constants (_LMBatch) and its starting shared (G, q) and local (R, p)."""
        rows = local0.shape[0]
        group = np.zeros(rows, np.int32) if group is None else np.asarray(group, np.int32)
        n_groups = int(group.max()) + 1
        free_shared = np.broadcast_to(np.asarray(free_shared, bool), (n_groups, self.q))
        free_local = np.broadcast_to(np.asarray(free_local, bool), (n_groups, self.p))
        coupled = free_shared.any(axis=1)                       # (G,)
        shared = np.broadcast_to(np.asarray(shared0, np.float32), (n_groups, self.q)).copy()
        local = np.asarray(local0, np.float32).copy()
        informs = np.asarray(informs_shared, np.float32) * coupled[group]
        w = np.asarray(point_weight, np.float32)
        data = jax.tree.map(np.asarray, data)
        free_rows = np.concatenate([free_shared[group], free_local[group]], axis=1)
        basis = self._basis(free_rows)
        # Huber scale: the noise floor, or the fit's current residual level if that is larger, so a
        # far-off starting model is still fitted by (fast) least squares while false detections
        # decimetres away stay down-weighted.
        scale = self._scale(shared[group], local, data, point_weight, noise_floor_m)
        if local_prior is None:
            prior_mean, prior_prec = np.zeros((rows, self.p)), np.zeros((rows, self.p, self.p))
        else:
            fl2 = free_local[group].astype(np.float64)
            prior_mean = np.asarray(local_prior[0], np.float64)
            prior_prec = np.asarray(local_prior[1], np.float64) * fl2[:, :, None] * fl2[:, None, :]
        b = _LMBatch(rows, group, n_groups, free_shared, free_local, coupled, informs, w, data, basis, scale,
                     free_shared[group].astype(np.float32), free_local[group].astype(np.float32),
                     free_local[group].astype(np.float64), prior_mean, prior_prec, *bounds, tolerance)
        return b, shared, local

    def _total_cost(self, b: "_LMBatch", sh, loc):
        d = np.asarray(loc, np.float64) - b.prior_mean
        return np.asarray(self._cost(sh[b.group], loc, b.data, b.w, b.scale)) + 0.5 * np.einsum(
            "np,npq,nq->n", d, b.prior_prec, d)

    def _total_cost_rows(self, b: "_LMBatch", sh, loc, rows_sel):
        """_total_cost of the rows `rows_sel` (bool (R,)) only."""
        sel = np.flatnonzero(rows_sel)
        sub = jax.tree.map(lambda x: x[sel], b.data)
        c = np.asarray(self._cost(sh[b.group][sel], loc[sel], sub, b.w[sel], b.scale))
        d = np.asarray(loc[sel], np.float64) - b.prior_mean[sel]
        return c + 0.5 * np.einsum("np,npq,nq->n", d, b.prior_prec[sel], d)

    def _linearize_rows(self, b: "_LMBatch", sh, loc, rows_sel=None):
        """(R, q+p, q+p), (R, q+p) in float64; rows outside `rows_sel` get zeros (no step)."""
        sel = np.arange(b.rows) if rows_sel is None else np.flatnonzero(rows_sel)
        hess = np.zeros((b.rows, self.q + self.p, self.q + self.p))
        grad = np.zeros((b.rows, self.q + self.p))
        if len(sel):
            sub = jax.tree.map(lambda x: x[sel], b.data)
            h, g, _ = self._linearize(sh[b.group][sel], loc[sel], sub, b.w[sel], b.basis[sel], b.scale)
            hess[sel], grad[sel] = np.asarray(h, np.float64), np.asarray(g, np.float64)
            hess[sel, self.q:, self.q:] += b.prior_prec[sel]
            grad[sel, self.q:] += np.einsum("npq,nq->np", b.prior_prec[sel],
                                            np.asarray(loc[sel], np.float64) - b.prior_mean[sel])
        return hess, grad

    def _flat_rows(self, b: "_LMBatch", hess, grad, act, cost) -> np.ndarray:
        """(R,) bool: the active rows (of problems without free theta) whose full Gauss-Newton step
        would lower their cost by less than `tolerance` of it: converged, whatever their damping (at
        the optimum float32 round-off rejects every step, and raising the damping to its ceiling would
        cost a dozen more linearisations)."""
        flat = np.zeros(b.rows, bool)
        solo_rows = act & ~b.coupled[b.group]
        if solo_rows.any():
            fl_sel = b.fl_np[solo_rows]
            a_blk = hess[solo_rows, self.q:, self.q:]
            a_blk = a_blk + np.eye(self.p) * ((1.0 - fl_sel)[:, None, :] + 1e-9 * np.abs(a_blk).max((1, 2))[:, None, None])
            g_blk = grad[solo_rows, self.q:] * fl_sel
            dec = 0.5 * np.einsum("np,np->n", g_blk, np.linalg.solve(a_blk, g_blk[..., None])[..., 0])
            flat[solo_rows] = np.isfinite(cost[solo_rows]) & (dec < b.tolerance * np.maximum(cost[solo_rows], 1e-30))
        return flat

    def _lm_iteration(self, b: "_LMBatch", st: "_LMState") -> "_LMState | None":
        """One LM iteration over the rows and problems not yet converged: the state after it, or None
        where none is left (the fit ends)."""
        coupled_rows = b.coupled[b.group]
        act = np.where(coupled_rows, ~st.group_done[b.group], ~st.row_done)
        if not act.any():
            return None
        hess, grad = self._linearize_rows(b, st.shared, st.local, act)
        flat = self._flat_rows(b, hess, grad, act, st.cost)
        row_done = st.row_done | flat
        if flat.any():
            act = act & ~flat
            if not act.any():
                return None
            hess[flat], grad[flat] = 0.0, 0.0
        d_s, d_l, (_, _, own_step) = self._solve(hess, grad, b.informs, b.fs_rows, b.fl_rows, b.group,
                                                 b.n_groups, st.lam_s, st.lam_l)
        return self._take_steps(b, dataclasses.replace(st, row_done=row_done), act, np.asarray(d_s),
                                np.asarray(d_l), own_step)

    def _take_steps(self, b: "_LMBatch", st: "_LMState", act, d_s, d_l, own_step) -> "_LMState":
        """The steps judged and taken (or not), the damping and the convergence updated. Steps are
        judged per row: one trajectory whose linearisation is poor (a bounce that moved to another
        step, a spin far off) must not block the steps of all the others. A problem with free theta
        takes its theta step when its informing rows, each with the better of its joint step and its
        old quantities under the new theta, lower their total; otherwise theta stays and each row tries
        its own step given theta."""
        group, n_groups, coupled, cost = b.group, b.n_groups, b.coupled, st.cost
        shared, local = st.shared, st.local
        coupled_rows = coupled[group]
        g_act = np.bincount(group, act, n_groups) > 0
        new_shared = np.where((coupled & g_act)[:, None], _clip(shared + d_s, b.lo, b.hi), shared)
        new_local = np.where(act[:, None], _clip(local + d_l, b.local_lo, b.local_hi), local)
        joint = np.full(b.rows, np.inf)
        joint[act] = _finite(self._total_cost_rows(b, new_shared, new_local, act))   # both stepped
        keep_old = np.full(b.rows, np.inf)
        worse = act & coupled_rows & ~(joint <= cost)
        if worse.any():
            keep_old[worse] = _finite(self._total_cost_rows(b, new_shared, local, worse))
        best_new = np.where(act, np.minimum(joint, keep_old), cost)
        old_total = np.bincount(group, b.informs * np.where(np.isfinite(cost), cost, 1e30), n_groups)
        new_total = np.bincount(group, b.informs * np.where(np.isfinite(best_new), best_new, 1e30), n_groups)
        group_ok = coupled & g_act & (new_total <= old_total)
        row_group_ok = group_ok[group]
        own_local = _clip(local + own_step, b.local_lo, b.local_hi)
        # Rows without a theta step (no free theta, or theta rejected): their own step.
        solo = act & ~row_group_ok
        own_cost = np.full(b.rows, np.inf)
        uncoupled = solo & ~coupled_rows
        own_cost[uncoupled] = joint[uncoupled]            # no theta: the joint step is the own step
        need = solo & coupled_rows
        if need.any():
            own_cost[need] = _finite(self._total_cost_rows(b, shared, own_local, need))
        take_joint = row_group_ok & (joint <= keep_old)
        take_own = solo & (own_cost <= cost)
        shared = np.where(group_ok[:, None], new_shared, shared)
        new_cost = np.where(take_joint, joint, np.where(row_group_ok, keep_old, np.where(take_own, own_cost, cost)))
        local = np.where(take_joint[:, None], new_local,
                         np.where(take_own[:, None], np.where(uncoupled[:, None], new_local, own_local), local))
        stepped = take_joint | take_own
        lam_s = np.where(g_act, np.clip(np.where(group_ok, st.lam_s * LAMBDA_DOWN, st.lam_s * LAMBDA_UP), 1e-9,
                                        LAMBDA_MAX), st.lam_s).astype(np.float32)
        lam_l = np.where(act, np.clip(np.where(stepped, st.lam_l * LAMBDA_DOWN, st.lam_l * LAMBDA_UP), 1e-9,
                                      LAMBDA_MAX), st.lam_l).astype(np.float32)
        # Converged on an accepted step that no longer lowers the cost (a rejected step changes
        # nothing and only raises the damping), or when the damping is at its ceiling.
        c_old = np.where(np.isfinite(cost), cost, 0.0)
        c_new = np.where(np.isfinite(new_cost), new_cost, 0.0)
        row_rel = np.abs(c_old - c_new) / (c_old + 1e-12)
        row_done = st.row_done | (act & ~coupled_rows & ((stepped & (row_rel < b.tolerance)) | (lam_l >= LAMBDA_MAX)))
        old_sum = np.bincount(group, c_old, n_groups)
        new_sum = np.bincount(group, c_new, n_groups)
        rel = np.abs(old_sum - new_sum) / (old_sum + 1e-12)
        stuck = np.bincount(group, lam_l < LAMBDA_MAX, n_groups) == 0
        group_done = st.group_done | (coupled & g_act & ((group_ok & (rel < b.tolerance)) | ((lam_s >= LAMBDA_MAX) & stuck)))
        return _LMState(shared, local, new_cost, lam_s, lam_l, row_done, group_done)

    def _uncertainties(self, b: "_LMBatch", shared, local, cost, point_weight):
        """(shared_cov (G, q, q), local_sd (R, p)) at the optimum, from the Gauss-Newton Hessian scaled
        by each problem's residual variance."""
        group, n_groups, free_shared, free_local = b.group, b.n_groups, b.free_shared, b.free_local
        hess, grad = self._linearize_rows(b, shared, local)
        _, _, (schur, a, _) = self._solve(hess, grad, b.informs, b.fs_rows, b.fl_rows, group, n_groups,
                                       np.zeros(n_groups), np.zeros(b.rows))
        good = np.isfinite(cost)
        pw = np.asarray(point_weight)
        # Residual variance per problem: weighted squared residuals over the degrees of freedom.
        n_obs = np.bincount(group, 3.0 * pw.sum(1) * good, n_groups)
        n_par = free_shared.sum(1) + np.bincount(group, good * free_local[group].sum(1), n_groups)
        sq = np.bincount(group, 2.0 * np.where(good, cost, 0.0), n_groups)
        sigma2 = sq / np.maximum(n_obs - n_par, 1.0)
        schur = np.asarray(schur, np.float64)
        shared_cov = np.zeros((n_groups, self.q, self.q))
        for g in np.flatnonzero(b.coupled):      # a handful of tiny q x q inverses
            sub = np.ix_(free_shared[g], free_shared[g])
            shared_cov[g][sub] = np.linalg.pinv(schur[g][sub]) * sigma2[g]
        a = np.asarray(a, np.float64)
        fl_mask = free_local[group]
        a_reg = a + np.eye(self.p) * (~fl_mask)[:, None, :]
        local_var = np.abs(np.diagonal(np.linalg.pinv(a_reg), axis1=1, axis2=2)) * sigma2[group][:, None]
        return shared_cov, np.sqrt(local_var) * fl_mask

    def _scale(self, shared_rows, local, data, point_weight, noise_floor_m):
        r0 = np.linalg.norm(np.asarray(self._residuals(np.asarray(shared_rows, np.float32), np.asarray(local, np.float32),
                                                       data)), axis=-1)
        typical = np.nanmedian(np.where(np.asarray(point_weight) > 0, r0, np.nan))
        return np.float32(max(noise_floor_m, 1.5 * float(typical) if np.isfinite(typical) else noise_floor_m))

    def fold_shared(self, shared, local, data, free_shared, free_local, point_weight, noise_floor_m, group, fold,
                    n_folds: int, lo=None, hi=None) -> np.ndarray:
        """Cross-validation estimates of theta: for each problem g and fold k, one Gauss-Newton
        step from (shared[g], local) of the problem without the rows of fold k, i.e. the
        Schur-complement step of the rows outside k. From the all-rows optimum this is the
        influence of fold k removed; the rows' own quantities follow in the step but only
        theta is returned. Returns (G * n_folds, q), row g * n_folds + k."""
        group = np.asarray(group, np.int32)
        n_groups = shared.shape[0]
        free_shared = np.asarray(free_shared, bool)
        free_local = np.asarray(free_local, bool)
        free_rows = np.concatenate([free_shared[group], free_local[group]], axis=1)
        w = np.asarray(point_weight, np.float32)
        data = jax.tree.map(np.asarray, data)
        scale = self._scale(shared[group], local, data, point_weight, noise_floor_m)
        hess, grad, _ = self._linearize(np.asarray(shared[group], np.float32), np.asarray(local, np.float32),
                                        data, w, self._basis(free_rows), scale)
        hess, grad = np.asarray(hess, np.float64), np.asarray(grad, np.float64)
        q = self.q
        fl = free_local[group].astype(np.float64)
        eye_p = np.eye(self.p)
        a = hess[:, q:, q:]
        # Mild Marquardt damping of the rows' own directions (spin about the flight axis is barely
        # seen): the rows' quantities follow theta, not a near-singular direction.
        a = a + 1e-3 * np.diagonal(a, axis1=1, axis2=2)[:, :, None] * eye_p + eye_p * (1.0 - fl)[:, None, :] + 1e-12 * eye_p
        b, c = hess[:, q:, :q], hess[:, :q, :q]
        a_inv_b = np.linalg.solve(a, b)
        a_inv_g = np.linalg.solve(a, (grad[:, q:] * fl)[..., None])[..., 0]
        schur_rows = c - np.einsum("npq,npr->nqr", b, a_inv_b)
        rhs_rows = grad[:, :q] - np.einsum("npq,np->nq", b, a_inv_g)
        steps = np.zeros((n_groups * n_folds, q))
        for g in range(n_groups):
            free = free_shared[g]
            if not free.any():
                continue
            for k in range(n_folds):
                train = (group == g) & (fold != k)
                sch = schur_rows[train].sum(0)[np.ix_(free, free)]
                rhs = rhs_rows[train].sum(0)[free]
                # A touch of Marquardt damping keeps a direction the training rows barely see finite.
                sch = sch + 1e-9 * np.diag(np.diag(sch)) + 1e-12 * np.eye(len(sch))
                steps[g * n_folds + k, free] = -np.linalg.solve(sch, rhs)
        base = np.repeat(np.asarray(shared, np.float64), n_folds, axis=0)
        # The quadratic model can be poor along a direction the data barely see (one step from a
        # point that is not quite the optimum): each fold's step (theta with the rows' own
        # quantities following it) must not raise its training rows' cost, else it is halved.
        rows_k = [np.flatnonzero(fold != k) for k in range(n_folds)]
        tr_rows = np.concatenate(rows_k)
        tr_fold = np.concatenate([np.full(len(r), k) for k, r in enumerate(rows_k)])
        tr_data = jax.tree.map(lambda x: x[tr_rows], data)
        tr_w = np.asarray(point_weight)[tr_rows]
        tr_problem = group[tr_rows] * n_folds + tr_fold
        clip = (lambda x: np.clip(x, lo, hi)) if lo is not None else (lambda x: x)

        def train_cost(theta, scale_step):
            loc = local[tr_rows] - (scale_step[tr_problem][:, None] * a_inv_g[tr_rows]
                                    + np.einsum("npq,nq->np", a_inv_b[tr_rows], (theta - base)[tr_problem]))
            c = self._cost(np.asarray(theta[tr_problem], np.float32), np.asarray(loc, np.float32), tr_data,
                           tr_w, scale)
            c = np.where(np.isfinite(c), c, 1e30)
            return np.bincount(tr_problem, c, n_groups * n_folds)

        c0 = train_cost(base, np.zeros(n_groups * n_folds))
        alpha = np.ones(n_groups * n_folds)
        moving = np.any(steps != 0, axis=1)
        for _ in range(6):
            c1 = train_cost(clip(base + alpha[:, None] * steps), alpha)
            worse = moving & (c1 > c0 * (1 + 1e-6))
            if not worse.any():
                break
            alpha = np.where(worse, 0.5 * alpha, alpha)
        alpha = np.where(moving & (c1 > c0 * (1 + 1e-6)), 0.0, alpha)
        return clip(base + alpha[:, None] * steps).astype(np.float32)

    def _basis(self, free_rows: np.ndarray) -> np.ndarray:
        """(R, k, q + p) one-hot tangents of each row's free parameters (zero rows pad to k)."""
        k = int(_tangent_width(free_rows.sum(1)).max())
        basis = np.zeros((free_rows.shape[0], k, free_rows.shape[1]), np.float32)
        r, c = np.nonzero(free_rows)
        slot = np.cumsum(free_rows, axis=1)[r, c] - 1
        basis[r, slot, c] = 1.0
        return basis


def _tangent_width(counts):
    """Tangents a row with `counts` free parameters is linearised with: rounded up to TANGENT_BLOCK
    (at least one block), so few distinct kernel shapes are compiled."""
    return np.maximum(TANGENT_BLOCK, -(-np.asarray(counts) // TANGENT_BLOCK) * TANGENT_BLOCK)


def _solve(hess, grad, informs, free_shared, free_local, group, n_groups, lam_shared, lam_local):
    """Damped Gauss-Newton steps by the Schur complement on each problem's theta, in float64
    on the host (theta is nearly collinear with the initial states over a short flight: the
    complement is a small difference that float32 would lose); per-row blocks are batched."""
    hess = np.asarray(hess, np.float64)
    grad = np.asarray(grad, np.float64)
    informs = np.asarray(informs, np.float64)
    free_shared = np.asarray(free_shared, np.float64)
    free_local = np.asarray(free_local, np.float64)
    group = np.asarray(group)
    lam_shared = np.asarray(lam_shared, np.float64)
    lam_local = np.asarray(lam_local, np.float64)
    q = free_shared.shape[1]
    a = hess[:, q:, q:]
    b = hess[:, q:, :q]
    c = hess[:, :q, :q]
    g_local, g_shared = grad[:, q:], grad[:, :q]
    eye_p, eye_q = np.eye(a.shape[-1]), np.eye(q)
    # Marquardt scaling: damping proportional to each parameter's own curvature.
    diag_a = np.diagonal(a, axis1=1, axis2=2)
    a_damped = a + lam_local[:, None, None] * (diag_a[:, :, None] * eye_p) + 1e-12 * eye_p
    a_damped = a_damped + eye_p * (1.0 - free_local)[:, None, :]    # frozen -> identity rows
    a_inv_b = np.linalg.solve(a_damped, b)
    a_inv_g = np.linalg.solve(a_damped, g_local[..., None])[..., 0]
    schur_rows = informs[:, None, None] * (c - np.einsum("npq,npr->nqr", b, a_inv_b))
    rhs_rows = informs[:, None] * (g_shared - np.einsum("npq,np->nq", b, a_inv_g))
    schur = np.zeros((n_groups, q, q))
    rhs = np.zeros((n_groups, q))
    np.add.at(schur, group, schur_rows)
    np.add.at(rhs, group, rhs_rows)
    free_g = np.zeros((n_groups, q))
    np.maximum.at(free_g, group, free_shared)
    diag_s = np.diagonal(schur, axis1=1, axis2=2)
    schur_damped = (schur + lam_shared[:, None, None] * (diag_s[:, :, None] * eye_q)
                    + 1e-12 * eye_q + eye_q * (1.0 - free_g)[:, None, :])
    d_shared = -np.linalg.solve(schur_damped, rhs[..., None])[..., 0] * free_g
    d_local = -(a_inv_g + np.einsum("npq,nq->np", a_inv_b, d_shared[group])) * free_local
    return d_shared, d_local, (schur, a, -a_inv_g * free_local)
