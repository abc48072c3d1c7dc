"""The SPH force module: density, h, EOS, forces and timesteps inside the block leapfrog.

What one force evaluation does (GADGET-2's order, Springel 2005 sec. 5):

1. every gas particle's position is at the current time; inactive particles' entropy, density
   and h are *predicted* (A from the integrator's kick rate; rho <- rho exp(-div v dt),
   h <- h exp(div v dt / 3), as GADGET-2's drift does);
2. one octree over the gas (with a tree self-gravity on open boundaries: the octree over
   every particle, which the gravity walk then reuses, the SPH walks visiting its gas-holding
   nodes only: :meth:`.sph.GasTree.within`); density and h iteration for the active gas
   (:mod:`.density`);
3. pressure and sound speed from the EOS (:mod:`.eos`), the Balsara switch from div v and
   curl v; accelerations and entropy rates of the active gas (:mod:`.forces`);
4. the Courant step dt = 2 C h / v_sig (GADGET-2's form of CourantFac, h the support);
5. the Saitoh & Makino (2009) limiter: a particle's step is at most ``limiter_factor`` times
   its neighbours' (r < max(h_i, h_j)), and particles under way are woken (their step cut)
   when a neighbour opens a step that much shorter.

The entropy A = P / rho^gamma (Springel & Hernquist 2002) is the evolved thermal variable for
the adiabatic EOS; u = A rho^(gamma-1) / (gamma - 1) is written to snapshots.
"""

from __future__ import annotations

import logging
import math

import numba
import numpy as np
from numba import prange

from .._jit import njit
from ..kernels import DEFAULT_NGB, kernel_id
from ..simulation import ForceModule, State
from ..tree import build_octree
from ..tree.neighbours import distances2, gather_candidates, group_reach, images_exact
from ..tree.subtree import subset_tree
from .eos import EOS
from .sph import GasTree, _run_density, hydro_forces, scratch

__all__ = ["SPH", "alpha_ss"]

log = logging.getLogger("treesph")

_NO_LIMIT = np.iinfo(np.int64).max // 4
_SWITCH = {"balsara": " + Balsara", "none": "", "disc": " (disc form: every pair, no switch)",
           "cullen_dehnen": " (max; Cullen & Dehnen switch)"}


_LN2 = math.log(2.0)


def alpha_ss(alpha_av, h, H):
    """The Shakura-Sunyaev alpha that the disc-form viscosity (``switch="disc"``) gives, for the
    M4 kernel: alpha_SS = alpha_AV <h_M> / (10 H) (Lodato & Price 2010, eq. 29-30; Price et al.
    2018, eq. 124) with h_M Monaghan's smoothing length, half our support h: so
    alpha_SS = alpha_AV h / (20 H), h the support radius, H the disc scale height. Our
    Pi_ij = -(alpha/2) (c_i + c_j) w_ij / rho_ij equals Phantom's q_a / rho_a^2 + q_b / rho_b^2
    with v_sig = alpha c_s. This is the linear (c_s) part only: the -3 w_ij of v_sig on
    approaching pairs, which shear has as many of as receding ones, adds a viscosity of order
    alpha_AV (h / H)^2 more (the ring test measures 1.6-1.75 times this prediction at h/H ~
    1.2-2.9: docs/disc.md). Arrays broadcast.
    """
    return np.asarray(alpha_av) * np.asarray(h) / (20.0 * np.asarray(H))


@njit(cache=True, parallel=True)
def _limiter_kernel(gstart, gend, gc, ghw, opened, child, nxt, start, count, bmin, bmax, hmax,
                    x, y, z, h, steps, factor, L0, L1, L2, scratch, iscratch, climit, lim_self,
                    lim_thread, NO_LIMIT):
    """For opened tree-ordered particles i: lim_self[i] = factor * min_j steps[j] over their
    neighbours (r < max(h_i, h_j)); lim_thread[tid, j] = min(., factor * steps[i]) for those
    neighbours j (reduced over threads by the caller). Returns -1 if a buffer overflowed."""
    ng = gstart.shape[0]
    cx = scratch[0]
    cy = scratch[1]
    cz = scratch[2]
    chh = scratch[3]
    d2 = scratch[4]
    ci = iscratch[0]
    cst = iscratch[1]  # candidates' steps
    bad = 0
    for g in prange(ng):
        tid = numba.get_thread_id()
        s = gstart[g]
        e = gend[g]
        hg, anyo = group_reach(s, e, opened, h)
        if not anyo:
            continue
        nc = gather_candidates(gc[g, 0], gc[g, 1], gc[g, 2], ghw[g, 0], ghw[g, 1], ghw[g, 2],
                               hg, True, child, nxt, start, count, bmin, bmax, hmax, x, y, z,
                               h, L0, L1, L2, cx[tid], cy[tid], cz[tid], ci[tid])
        if nc < 0:
            bad += 1
            continue
        # pack the candidates (contiguous loads in the pair loop, one scattered write each)
        cxt = cx[tid]
        cyt = cy[tid]
        czt = cz[tid]
        cit = ci[tid]
        cs = cst[tid]
        ch2 = chh[tid]
        clim = climit[tid]
        hm = hg
        for jj in range(nc):
            j = cit[jj]
            ch2[jj] = h[j] * h[j]
            hm = max(hm, h[j])
            cs[jj] = steps[j]
            clim[jj] = NO_LIMIT
        exact = images_exact(hm, ghw[g, 0], ghw[g, 1], ghw[g, 2], L0, L1, L2)
        d2t = d2[tid]
        for k in range(s, e):
            if not opened[k]:
                continue
            hk2 = h[k] * h[k]
            smin = steps[k]
            mine = factor * steps[k]
            distances2(x[k], y[k], z[k], cxt, cyt, czt, nc, L0, L1, L2, exact, d2t)
            for jj in range(nc):
                r2 = d2t[jj]
                if r2 < hk2 or r2 < ch2[jj]:
                    smin = min(smin, cs[jj])
                    clim[jj] = min(clim[jj], mine)
            lim_self[k] = factor * smin
        for jj in range(nc):
            j = cit[jj]
            lim_thread[tid, j] = min(lim_thread[tid, j], clim[jj])
    return -1 if bad > 0 else 0


class SPH(ForceModule):
    """Smoothed particle hydrodynamics of the gas (particle type 0).

    Parameters
    ----------
    eos : an :class:`treesph.hydro.eos.EOS` (adiabatic, isothermal, locally isothermal).
    kernel : "cubic" (M4), "wendland_c2", "wendland_c4".
    n_ngb : neighbour number (4/3 pi h^3 rho / m; default per kernel, 58 for M4).
    courant : C of dt = 2 C h / v_sig (GADGET-2's CourantFac, 0.15 there).
    alpha : artificial viscosity alpha (GADGET-2's ArtBulkViscConst); with the Cullen & Dehnen
        switch, the largest alpha.
    switch : "balsara" (Balsara 1995: alpha scaled by |div v| / (|div v| + |curl v|)),
        "cullen_dehnen" (Cullen & Dehnen 2010: per-particle alpha between alpha_min and alpha
        that rises where the flow starts to converge and decays behind shocks), "disc" (the
        viscosity on receding pairs too and no switch: a shear viscosity that acts as a
        Shakura-Sunyaev alpha, :func:`alpha_ss`; Lodato & Price 2010), or "none".
    alpha_min : floor of the Cullen & Dehnen alpha.
    alpha_u : artificial conductivity (Price 2008), 0 = off.
    beta : coefficient of -w_ij in the viscosity's signal velocity v_sig = c_i + c_j - beta
        w_ij (Monaghan 1997: 3, GADGET-2's; 0 keeps the linear term only, the one the disc
        form's alpha_SS describes; the Courant step always uses 3).
    box : periodic box lengths (None, a number, or three; 0 = open axis).
    h_min, h_max : limits of h; h_tolerance : |dh|/h at convergence.
    limiter : apply the Saitoh & Makino timestep limiter with wake-up (factor ``limiter_factor``).
    u_min : floor on the internal energy (0 = none).
    """

    name = "SPH"
    #: G of the self-gravity when the gas softening follows h (set by the Simulation for
    #: gravity.adaptive_softening): the module then adds Price & Monaghan's correction force
    adaptive_G = None
    #: set by the Simulation for a tree self-gravity on open boundaries: the SelfGravity
    #: module whose softening supports go into this module's tree over every particle, which
    #: its walk then reuses (one tree per step for both walks)
    share_tree = None

    def __init__(self, eos: EOS, *, kernel: str = "cubic", n_ngb: float | None = None,
                 courant: float = 0.15, alpha: float = 0.8, switch: str = "balsara",
                 alpha_min: float = 0.0, alpha_u: float = 0.0, beta: float = 3.0, box=None,
                 h_min: float = 0.0, h_max: float = math.inf, h_tolerance: float = 1e-5,
                 max_iter: int = 60, limiter: bool = True, limiter_factor: int = 4,
                 u_min: float = 0.0):
        self.eos = eos
        self.kernel = kernel
        self._kind = kernel_id(kernel)
        self.n_ngb = float(DEFAULT_NGB[kernel] if n_ngb is None else n_ngb)
        if not self.n_ngb > 5:
            raise ValueError(f"hydro.n_ngb must be > 5, got {n_ngb!r}")
        for nm, v in (("courant", courant), ("h_tolerance", h_tolerance)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"hydro.{nm} must be finite and > 0, got {v!r}")
        if not (math.isfinite(alpha) and alpha >= 0):
            raise ValueError(f"hydro.alpha_visc must be finite and >= 0, got {alpha!r}")
        self.courant = float(courant)
        self.alpha = float(alpha)
        if switch not in ("balsara", "cullen_dehnen", "disc", "none"):
            raise ValueError(f"hydro.viscosity_switch must be 'balsara', 'cullen_dehnen', "
                             f"'disc' or 'none', got {switch!r}")
        self.switch = switch
        if not (math.isfinite(alpha_min) and 0 <= alpha_min <= alpha):
            raise ValueError(f"hydro.alpha_min must be in [0, alpha_visc = {alpha:g}], got "
                             f"{alpha_min!r}")
        self.alpha_min = float(alpha_min)
        if not (math.isfinite(alpha_u) and alpha_u >= 0):
            raise ValueError(f"hydro.conductivity must be finite and >= 0, got {alpha_u!r}")
        self.alpha_u = float(alpha_u)
        if not (math.isfinite(beta) and beta >= 0):
            raise ValueError(f"hydro.visc_beta must be finite and >= 0, got {beta!r}")
        self.beta = float(beta)
        from .sph import check_box

        self.box = check_box(box)
        self.h_min = float(h_min)
        self.h_max = float(h_max)
        self.h_tolerance = float(h_tolerance)
        self.max_iter = int(max_iter)
        self.limiter = bool(limiter)
        if int(limiter_factor) < 2 or int(limiter_factor) & (int(limiter_factor) - 1):
            raise ValueError(f"hydro.limiter_factor must be a power of two >= 2, got "
                             f"{limiter_factor!r}")
        self.limiter_factor = int(limiter_factor)
        self.u_min = float(u_min)
        self.n_not_converged = 0  # h iterations that did not converge, whole run
        self.n_clamped = 0
        self.last_not_converged = 0

    # ------------------------------------------------------------------ set-up

    def setup(self, particles, *, mode: str) -> None:
        p = particles
        self.gas = np.nonzero(p.ptype == 0)[0]
        ng = self.gas.shape[0]
        if ng == 0:
            raise ValueError("hydro: SPH is on but there are no gas particles (type 0)")
        self._wrap(p.pos)
        self._check_box(p.pos[self.gas])
        h0 = p.h[self.gas]
        guess = h0.copy() if np.all(h0 > 0) else None
        res = self._density_all(p.pos[self.gas], p.vel[self.gas], p.mass[self.gas], guess)
        self._rho = res.rho.copy()
        self._h = res.h.copy()
        self._omega = res.omega.copy()
        self._divv = res.divv.copy()
        self._curl = res.curl.copy()
        a0 = 1.0
        self._t_last = np.zeros(ng)
        if self.comoving is not None:
            self._check_comoving()
            a0 = self.comoving.a_begin
            self._t_last[:] = math.log(a0)
        self._vsig = np.zeros(ng)
        self._vsig_cd = np.zeros(ng)
        # per-particle viscosity alpha (Cullen & Dehnen: starts at alpha_min and rises at once
        # where the flow converges)
        self._alpha = np.full(ng, self.alpha_min if self.switch == "cullen_dehnen"
                              else self.alpha)
        u = p.u[self.gas].copy()
        if self.eos.evolves_entropy:
            bad = ~(np.isfinite(u) & (u >= 0))
            if bad.any():
                i = int(self.gas[np.argmax(bad)])
                raise ValueError(f"hydro: internal energy u of gas particle index {i} is "
                                 f"{p.u[i]!r}; it must be finite and >= 0")
        self.entropy = np.zeros(p.n)
        if self.eos.evolves_entropy:
            # comoving: u is physical, rho comoving (rho_phys = rho / a^3)
            self.entropy[self.gas] = self.eos.entropy_from_u(u, self._rho / a0 ** 3)
        self._gas_index = np.full(p.n, -1, np.int64)
        self._gas_index[self.gas] = np.arange(ng)
        self._tree: GasTree | None = None
        self._tlast_eval = None
        self._particles = p
        self.h_now = self._h.copy()  # h of every gas particle at the last evaluation
        self.synchronise(State(p, p.vel, math.log(a0), a=a0))

    def _check_comoving(self):
        """What the comoving form supports (docs/cosmology.md)."""
        for bad, what in ((not self.eos.evolves_entropy, f"hydro.eos = {self.eos.kind!r} "
                           "(only the adiabatic EOS)"),
                          (self.alpha_u > 0, "hydro.conductivity > 0")):
            if bad:
                raise ValueError(f"hydro: {what} is not available in comoving runs "
                                 "(cosmology.enabled = true)")

    def _wrap(self, pos):
        for a in range(3):
            L = self.box[a]
            if L > 0:
                np.mod(pos[:, a], L, out=pos[:, a])
                pos[pos[:, a] >= L, a] = 0.0  # mod can round up to L

    def _check_box(self, pos):
        for a in range(3):
            L = self.box[a]
            if L > 0 and not np.all((pos[:, a] >= 0) & (pos[:, a] < L)):
                raise ValueError(f"hydro: gas outside the periodic box along {'xyz'[a]}")

    def _density_all(self, pos, vel, mass, guess):
        from .sph import density

        res = density(pos, mass, guess, vel=vel, n_ngb=self.n_ngb, kernel=self.kernel,
                      box=self.box, tol=self.h_tolerance, max_iter=self.max_iter,
                      h_min=self.h_min, h_max=self.h_max)
        self._count(res.status)
        return res

    def _count(self, status):
        nc = int(np.count_nonzero(status == 2))
        self.last_not_converged = nc
        self.n_not_converged += nc
        self.n_clamped += int(np.count_nonzero((status == 3) | (status == 4)))
        if nc:
            log.warning("hydro: the h iteration did not converge for %d particle(s) this step",
                        nc)
        if np.any(status == 5):
            raise RuntimeError("hydro: neighbour buffers overflowed after regrowing (bug)")

    def fields(self) -> dict[str, np.ndarray]:
        """Scalars the integrator evolves: the entropy (adiabatic EOS)."""
        return {"entropy": self.entropy} if self.eos.evolves_entropy else {}

    # ------------------------------------------------------------------ forces

    def accelerations(self, state: State, active: np.ndarray):
        p = state.particles
        t = state.time
        self._wrap(p.pos)
        gas = self.gas
        gi = self._gas_index[active]
        is_gas = gi >= 0
        ga = gi[is_gas]  # active gas, gas-local indices
        ng = gas.shape[0]
        act = np.zeros(ng, np.bool_)
        act[ga] = True
        # predicted rho and h of the inactive gas (GADGET-2 drift); comoving: div v is that of
        # the canonical momentum, so the time is the drift factor int dt / a^2
        if state.comoving:
            dt = self.comoving.drift(self._t_last, np.full(ng, t))
        else:
            dt = t - self._t_last
        # bounded: within its Courant step |div v| dt is ~C, so the bound (h at most doubled or
        # halved by a prediction) only acts on gas stepping far beyond it, where the unbounded
        # exponential sent h to 1e-124 (a 1e5 disc at a fixed step); the density loop then
        # finds the true h from a sane guess
        x = np.clip(self._divv * dt / 3.0, -_LN2, _LN2)
        h_pred = self._h * np.exp(x)
        rho_pred = self._rho * np.exp(-3.0 * x)
        pos = p.pos[gas]
        vel = state.vel[gas]
        mass = p.mass[gas]
        sg = self.share_tree
        if sg is None:
            gt = GasTree(pos, mass, h_pred, box=self.box)
        elif ng == p.n:
            # every particle gas: the gas tree is the gravity tree
            gt = GasTree(pos, mass, h_pred, box=self.box, leaf_size=sg.leaf_size,
                         soft=sg.tree_supports(p, h_pred))
        else:
            # gas and collisionless: the gravity tree over everyone; the SPH walks visit its
            # gas-holding nodes only (GADGET-2's one tree)
            full = build_octree(p.pos, p.mass, sg.tree_supports(p, h_pred),
                                leaf_size=sg.leaf_size)
            gt = GasTree.within(full, self._gas_index >= 0, h_pred, box=self.box)
        self._tree = gt
        # density for the active gas
        n = ng
        out = [np.zeros(n) for _ in range(5)] + [np.zeros(n, np.int64), np.full(n, -1, np.int64)]
        _run_density(gt, self._kind, self.n_ngb, self.h_tolerance, self.max_iter, self.h_min,
                     self.h_max, gt.tree_order(act), gt.tree_order(mass), gt.tree_order(vel),
                     out, grow=1.1)  # the predicted h is a close guess
        rho_t, drho_t, omega_t, divv_t, curl_t, nngb_t, status_t = out
        h_new = gt.caller_order(gt.h)

        def sel(a):
            return gt.caller_order(a)[ga]

        self._count(gt.caller_order(status_t)[ga])
        divv_new = sel(divv_t)
        if state.comoving and self.switch == "cullen_dehnen":
            # the switch's physical quantities: div v = div_x p / a^2 + 3 H, times in cosmic
            # time (the canonical momentum's divergence alone ignores the Hubble flow)
            t_old = self._t_last[ga]
            a_old = np.exp(t_old)
            H_old = np.asarray(self.comoving.cosmo.hubble(a_old), dtype=np.float64)
            dv_old = self._divv[ga] / a_old ** 2 + 3.0 * H_old
            dv_new = divv_new / state.a ** 2 + 3.0 * state.hubble
            dt_d = self.comoving.field_kick(t_old, np.full(ga.shape[0], t))
            ddivv = np.where(dt_d > 0, (dv_new - dv_old) / np.where(dt_d > 0, dt_d, 1.0), 0.0)
        else:
            dt_d = t - self._t_last[ga]
            ddivv = np.where(dt_d > 0, (divv_new - self._divv[ga])
                             / np.where(dt_d > 0, dt_d, 1.0), 0.0)
        self._rho[ga] = sel(rho_t)
        self._h[ga] = h_new[ga]
        self._omega[ga] = sel(omega_t)
        self._divv[ga] = divv_new
        self._curl[ga] = sel(curl_t)
        self._t_last[ga] = t
        self._check_density(ga, gas, p, t)
        h_pred[ga] = self._h[ga]
        rho_pred[ga] = self._rho[ga]
        # EOS with predicted entropy
        A = state.fields.get("entropy") if state.fields else None
        A_gas = A[gas] if A is not None else None
        P, cs = self.eos.pressure(rho_pred, A_gas, pos)
        if self.switch == "balsara":
            dv = np.abs(self._divv)
            bal = dv / (dv + np.abs(self._curl) + 1e-4 * cs / h_pred)
        else:
            bal = np.ones(ng)
        if self.switch == "cullen_dehnen":
            if state.comoving:
                a, gm = state.a, self.eos.gamma
                cfac = a ** (-1.5 * (gm - 1.0))  # comoving -> physical sound speeds
                self._cullen_dehnen(ga, ddivv, dt_d, cs[ga] * cfac,
                                    divv=self._divv[ga] / a ** 2 + 3.0 * state.hubble,
                                    curl=self._curl[ga] / a ** 2, h=a * self._h[ga],
                                    vsig=self._vsig_cd[ga] * cfac)
            else:
                self._cullen_dehnen(ga, ddivv, dt_d, cs[ga])
        u_gas = None
        if self.alpha_u > 0:
            u_gas = (self.eos.u_from_entropy(A_gas, rho_pred) if A_gas is not None
                     else self.eos.u_isothermal(pos))
        vel_f, hub_w = vel, 0.0
        gm = self.eos.gamma
        if state.comoving:
            # the viscosity in comoving variables (GADGET-2 hydra.c): velocities and the
            # Hubble flow a^2 H r scaled by a^((3 gamma - 5) / 2), so that with the comoving
            # sound speeds sqrt(gamma P / rho) the kernel's Pi is the comoving one
            fac_mu = state.a ** (0.5 * (3.0 * gm - 5.0))
            vel_f = vel * fac_mu
            hub_w = fac_mu * state.a * state.a * state.hubble
        acc_g, dA_g, vsig, vcd = hydro_forces(
            gt, vel_f, mass, h_pred, rho_pred, self._omega, P, cs, gamma=gm,
            balsara=bal, alpha=self._alpha, active=act, kernel=self.kernel, u=u_gas,
            alpha_u=self.alpha_u, return_vsig_cd=True, all_pairs=self.switch == "disc",
            hubble_w=hub_w, beta_visc=self.beta)
        self.h_now = h_pred
        if sg is not None and sg.adaptive_softening:
            # the h of this step
            gt.set_soft(gt.shared.to_tree_order(sg.tree_supports(p, h_pred)))
        if self.adaptive_G is not None:
            acc_g += self._softening_correction(gt, p, mass, h_pred, rho_pred, act,
                                                gt.caller_order(status_t))
        if state.comoving:
            # dp/dt = a^(-3 (gamma - 1)) (comoving SPH acceleration) = (1/a) a^(4 - 3 gamma)
            # (...): the integrator's kick is int dt / a; dA/dt in physical time
            acc_g *= state.a ** (4.0 - 3.0 * gm)
            dA_g *= state.a ** (0.5 * (1.0 - 3.0 * gm))
        self._vsig[ga] = vsig[ga]
        self._vsig_cd[ga] = vcd[ga]
        acc = np.zeros((active.shape[0], 3))
        acc[is_gas] = acc_g[ga]
        pot = np.zeros(active.shape[0])
        self._tlast_eval = t
        if self.eos.evolves_entropy:
            dA = np.zeros(active.shape[0])
            dA[is_gas] = dA_g[ga]
            return acc, pot, {"entropy": dA}
        return acc, pot, {}

    def _check_density(self, ga, gas, p, t):
        """A non-finite h or rho (e.g. gas far beyond its Courant step) would poison every
        neighbour's force: stop here, naming the particle where it starts."""
        ok = np.isfinite(self._h[ga]) & np.isfinite(self._rho[ga]) & (self._rho[ga] > 0)
        if ok.all():
            return
        j = int(ga[np.argmin(ok)])
        i = int(gas[j])
        raise ValueError(
            f"hydro: the density of gas particle index {i} (id {int(p.ids[i])}) at t = {t!r} "
            f"is not finite (h = {self._h[j]!r}, rho = {self._rho[j]!r}, position "
            f"{p.pos[i].tolist()}); its steps are probably far longer than its Courant step "
            f"(a fixed timestep, or gas falling into a softened point mass): use block "
            f"timesteps or a smaller step, or a sink to take that gas")

    def _cullen_dehnen(self, ga, ddivv, dt, cs, *, divv=None, curl=None, h=None, vsig=None):
        """Cullen & Dehnen (2010) alpha of the active gas ga (their eq. 13-16).

        A_i = xi_i max(-d(div v)/dt, 0) where div v < 0 (else 0), with d(div v)/dt from the
        particle's last two density evaluations and the shock indicator
        xi_i = (2 div v)^2 / ((2 div v)^2 + |curl v|^2) (their eq. 18 with R_i = 0 and
        |curl v|^2 for the shear tensor: a simplification);
        alpha_loc = alpha_max A h^2 / (A h^2 + v_sig^2) (h the support, v_sig their eq. 14:
        max_j (c_i + c_j)/2 - min(w_ij, 0) from the last force evaluation); alpha jumps up to
        alpha_loc, and otherwise decays towards it as exp(-dt / tau), tau = h / (2 l v_sig),
        l = 0.1 (Phantom's decay constant with h = 2 h_Phantom). ``divv``, ``curl``, ``h``,
        ``vsig`` (of ga) replace the stored ones: a comoving run passes physical values.
        """
        dv = self._divv[ga] if divv is None else divv
        cu = self._curl[ga] if curl is None else curl
        num = 4.0 * dv * dv
        den = num + cu * cu
        xi = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
        A = np.where(dv < 0, xi * np.maximum(-ddivv, 0.0), 0.0)  # converging flow only
        h = self._h[ga] if h is None else h
        vcd = self._vsig_cd[ga] if vsig is None else vsig
        vs = np.where(vcd > 0, vcd, cs)
        Ah2 = A * h * h
        loc = self.alpha * Ah2 / (Ah2 + vs * vs)
        loc = np.maximum(loc, self.alpha_min)
        old = self._alpha[ga]
        tau = h / (0.2 * vs)
        decayed = loc + (old - loc) * np.exp(-dt / tau)
        self._alpha[ga] = np.where(loc >= old, loc, decayed)

    def timestep(self, state: State, acc: np.ndarray, active: np.ndarray):
        gi = self._gas_index[active]
        dt = np.full(active.shape[0], np.inf)
        g = gi >= 0
        dt[g] = 2.0 * self.courant * self._h[gi[g]] / self._vsig[gi[g]]
        if state.comoving:
            # physical dt = 2 C a h / (a^(3 (1 - gamma) / 2) v_sig) (GADGET-2 timestep.c), in
            # ln a: times H
            dt *= state.hubble * state.a ** (0.5 * (3.0 * self.eos.gamma - 1.0))
        return dt

    def limit_steps(self, idx, want, steps):
        """The limiter hook of :class:`treesph.integrator.BlockLeapfrog`: the largest step
        (ticks) each particle may take, from its neighbours' steps."""
        n = steps.shape[0]
        limit = np.full(n, _NO_LIMIT, np.int64)
        if not self.limiter:
            return limit
        if self._tree is None:
            # after a restart: every particle is synchronised, so this is the tree of the
            # last force evaluation (same positions, same h)
            p = self._particles
            self._tree = GasTree(p.pos[self.gas], p.mass[self.gas], self._h, box=self.box)
        gt = self._tree
        s_all = steps.copy()
        s_all[idx] = want
        gas = self.gas
        opened = np.zeros(gas.shape[0], np.bool_)
        gi = self._gas_index[idx]
        opened[gi[gi >= 0]] = True
        if not opened.any():
            return limit
        t = gt.tree
        s_t = gt.tree_order(s_all[gas])
        nt = numba.get_num_threads()
        lim_thread = np.full((nt, gas.shape[0]), _NO_LIMIT, np.int64)
        lim_self = np.full(gas.shape[0], _NO_LIMIT, np.int64)
        cap = 4096
        while True:
            lim_thread[:] = _NO_LIMIT
            rc = _limiter_kernel(gt.gstart, gt.gend, gt.gc, gt.ghw, gt.tree_order(opened),
                                 t.child, t.next, t.start, t.count, t.bmin, t.bmax, t.hmax,
                                 t.x, t.y, t.z, gt.h, s_t, self.limiter_factor, *gt.box,
                                 *scratch(cap, 5), np.empty((nt, cap), np.int64), lim_self,
                                 lim_thread, _NO_LIMIT)
            if rc == 0:
                break
            cap *= 4
        lim_t = np.minimum(lim_self, lim_thread.min(axis=0))
        limit[gas] = gt.caller_order(lim_t)
        return limit

    def _softening_correction(self, gt, p, mass, h, rho, act, status):
        """Price & Monaghan (2007) correction force of the adaptive gas softening (the
        gravity of gas softened at h; treesph.hydro.gravsoft)."""
        from .gravsoft import adaptive_softening_terms

        keep = (p.ptype != 0) & (p.ptype != 5)  # sinks: their own module
        oth = None
        if keep.any():
            if gt.shared is not gt.tree:
                # the run's one tree, restricted to these particles (no second build)
                oth = subset_tree(gt.shared, keep)
            else:
                oth = (p.pos[keep], p.mass[keep])
        clamped = act & ((status == 3) | (status == 4))
        _zeta, corr = adaptive_softening_terms(gt, mass, h, rho, self._omega, active=act,
                                               G=self.adaptive_G, kernel=self.kernel,
                                               others=oth, clamped=clamped)
        return corr

    # ------------------------------------------------------------------ sinks

    def internal_energy(self, idx) -> np.ndarray:
        """Specific internal energy u of the gas particles ``idx`` (run indices) now: from
        the entropy and the last density (physical; for particles whose step just ended)."""
        gi = self._gas_index[idx]
        if np.any(gi < 0):
            raise ValueError("hydro: internal_energy of a particle that is not gas")
        if self.eos.evolves_entropy:
            return self.eos.u_from_entropy(self.entropy[idx], self._rho[gi])
        return self.eos.u_isothermal(self._particles.pos[idx])

    def removal_energy(self, idx) -> float:
        """Change of the other gas particles' thermal energy when the gas particles ``idx``
        (run indices) leave: each neighbour k loses m_j W(r_kj, h_k) of its density at fixed
        entropy, u_k = A_k rho_k^(gamma - 1) / (gamma - 1) (0 for the isothermal EOS, whose
        u does not depend on rho). Densities are the last evaluated, h the current (a first
        order estimate of what the neighbours' next density evaluation shows)."""
        if not self.eos.evolves_entropy or len(idx) == 0:
            return 0.0
        from ..kernels import W

        p = self._particles
        gas = self.gas
        gone = np.zeros(p.n, np.bool_)
        gone[idx] = True
        left = ~gone[gas]
        pos = p.pos[gas]
        drho = np.zeros(gas.shape[0])
        for i in np.asarray(idx):
            r = np.linalg.norm(pos - p.pos[i], axis=1)
            near = left & (r < self.h_now)
            drho[near] -= p.mass[i] * W(r[near], self.h_now[near], self.kernel)
        k = np.flatnonzero(drho)
        if k.shape[0] == 0:
            return 0.0
        A = self.entropy[gas[k]]
        rho = self._rho[k]
        u0 = self.eos.u_from_entropy(A, rho)
        u1 = self.eos.u_from_entropy(A, np.maximum(rho + drho[k], 1e-300))
        return float(np.dot(p.mass[gas[k]], u1 - u0))

    def remove_particles(self, keep: np.ndarray) -> None:
        """Drop the particles where ``keep`` is False (accreted gas) from the gas arrays."""
        kg = keep[self.gas]
        for name in ("_rho", "_h", "_omega", "_divv", "_curl", "_t_last", "_vsig", "_vsig_cd",
                     "_alpha", "h_now"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[kg]))
        new_index = np.cumsum(keep) - 1
        self.gas = np.ascontiguousarray(new_index[self.gas[kg]])
        if self.gas.shape[0] == 0:
            raise ValueError("hydro: the sinks accreted every gas particle")
        self.entropy = np.ascontiguousarray(self.entropy[keep])
        n = int(keep.sum())
        self._gas_index = np.full(n, -1, np.int64)
        self._gas_index[self.gas] = np.arange(self.gas.shape[0])
        self._tree = None  # rebuilt on demand (the limiter) or at the next evaluation

    # ------------------------------------------------------------------ state for output

    def synchronise(self, state: State) -> None:
        """Write u, rho, h of the gas into the particles (snapshots, diagnostics)."""
        p = state.particles
        gas = self.gas
        p.rho[gas] = self._rho
        p.h[gas] = self._h
        if self.eos.evolves_entropy:
            # physical u: rho_phys = rho / a^3 (a = 1 outside comoving runs)
            u = self.eos.u_from_entropy(self.entropy[gas], self._rho / state.a ** 3)
        else:
            u = self.eos.u_isothermal(p.pos[gas])
        p.u[gas] = u

    def snapshot_fields(self) -> dict:
        gas = self.gas
        p = self._particles
        A = self.entropy[gas] if self.eos.evolves_entropy else None
        P, _ = self.eos.pressure(self._rho, A, p.pos[gas])
        out = {"Pressure": P}
        if A is not None:
            out["Entropy"] = A
        return out

    def describe(self) -> str:
        lim = (f"limiter x{self.limiter_factor} with wake-up" if self.limiter else "no limiter")
        cond = f", conductivity alpha_u = {self.alpha_u:g}" if self.alpha_u else ""
        if self.beta != 3.0:
            cond += f", v_sig = c_i + c_j - {self.beta:g} w_ij in the viscosity"
        box = ("periodic box " + " x ".join(f"{b:g}" for b in self.box)
               if np.any(self.box > 0) else "open boundaries")
        return (f"hydro: SPH ({self.kernel} kernel, {self.n_ngb:g} neighbours, entropy "
                f"formulation with grad-h), {self.eos.describe()}, viscosity alpha = "
                f"{self.alpha:g}{_SWITCH[self.switch]}{cond}, Courant C = "
                f"{self.courant:g} (dt = 2 C h / v_sig), {lim}, {box}")
