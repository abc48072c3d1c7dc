"""SPH accelerations and entropy rates: the entropy formulation with grad-h terms.

GADGET-2 (Springel 2005, eq. 7-10; Springel & Hernquist 2002, eq. 12), with h the support:

    dv_i/dt = - sum_j m_j [ f_i P_i / rho_i^2 grad_i W_ij(h_i) + f_j P_j / rho_j^2 grad_i W_ij(h_j)
                            + Pi_ij grad_i Wbar_ij ],          f_i = 1 / Omega_i,

    dA_i/dt = (gamma - 1) / (2 rho_i^(gamma - 1)) sum_j m_j Pi_ij v_ij . grad_i Wbar_ij,

Wbar_ij the mean of the kernels at h_i and h_j. Artificial viscosity (Monaghan 1997 signal
velocity; GADGET-2 eq. 14): for approaching pairs (w_ij = v_ij . r_ij / |r_ij| < 0)

    Pi_ij = - (alpha_ij / 2) v_sig w_ij / rho_ij * (F_i + F_j) / 2,
    v_sig = c_i + c_j - beta w_ij,  rho_ij = (rho_i + rho_j) / 2,  alpha_ij = (alpha_i + alpha_j)/2,

beta = 3 (Monaghan 1997; ``hydro.visc_beta``), the quadratic term's weight: beta = 0 leaves the
linear term alone, which is what the disc form's alpha_SS calibration describes (Chen & Nixon
2025 find Phantom's quadratic term too dissipative in discs); the Courant step keeps beta = 3,

with F the Balsara (1995) switch |div v| / (|div v| + |curl v| + 1e-4 c / h) (or 1 when off).
The disc form (Lodato & Price 2010, sec. 3; Phantom's disc viscosity) applies the same Pi_ij
to receding pairs too (w_ij in place of min(w_ij, 0); the -3 w_ij of v_sig only for
approaching ones), with F = 1, so that the viscosity acts on shear as a Shakura-Sunyaev
alpha; see :func:`treesph.hydro.module.alpha_ss`.
Artificial conductivity (Price 2008, eq. 28; optional, alpha_u > 0):

    du_i/dt += sum_j m_j alpha_u v_sig,u (u_i - u_j) / rho_ij dWbar_ij/dr,
    v_sig,u = sqrt(|P_i - P_j| / rho_ij),

added to the entropy rate as dA_i/dt += (gamma - 1) / rho_i^(gamma - 1) du_i/dt; it is
antisymmetric in m_i du_i, so it only moves heat. The pair bracket is the same number seen from
i and from j, so momentum is conserved to round-off. The signal velocity
max_j (c_i + c_j - 3 min(w_ij, 0)) over neighbours (r < max(h_i, h_j)) sets the Courant step.
Pairs are found with the symmetric search.
"""

from __future__ import annotations

import math

import numba
from numba import prange

from .._jit import njit
from .._softening import FASTMATH
from ..kernels import kernel_df, kernel_sigma
from ..tree.neighbours import (distances2, gather_candidates, group_reach, images_exact,
                               min_image)

__all__ = ["force_kernel"]


@njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def force_kernel(kind, gamma, gstart, gend, gc, ghw, active, child, nxt, start, count, bmin,
                 bmax, hmax, x, y, z, m, vx, vy, vz, h, rho, omega, P, cs, balsara, alpha,
                 u, alpha_u, all_pairs, beta_visc, hubble_w, L0, L1, L2, scratch, iscratch, ax,
                 ay, az,
                 dA, vsig, vsig_cd, status):
    """Hydro acceleration (ax, ay, az), entropy rate dA and max signal velocity of every
    active tree-ordered particle. ``status`` is set to 5 for targets whose group overflowed
    the candidate buffers (call again with larger scratch), 0 otherwise. ``scratch`` is
    (18, threads, cap) float64, ``iscratch`` (2, threads, cap) int64. ``u``: internal
    energies, used by the conductivity when ``alpha_u`` > 0. ``all_pairs``: apply the
    viscosity to receding pairs too (the disc form). ``beta_visc``: the coefficient of -w_ij
    in the viscosity's signal velocity (Monaghan's 3; the Courant step keeps 3). ``hubble_w``:
    w_ij += hubble_w r_ij,
    the Hubble flow of comoving runs (GADGET-2's hubble_a2 r^2 in v_ij . r_ij). ``vsig_cd``:
    Cullen & Dehnen's (2010, eq. 14) signal speed max_j (c_i + c_j)/2 - min(w_ij, 0), for
    their switch.

    The candidates' properties are copied into contiguous per-thread rows once per group, so
    the per-target loops read no scattered memory.
    """
    ng = gstart.shape[0]
    sg = kernel_sigma(kind)
    for g in prange(ng):
        tid = numba.get_thread_id()
        s = gstart[g]
        e = gend[g]
        hg, any_active = group_reach(s, e, active, h)
        if not any_active:
            continue
        cx = scratch[0, tid]
        cy = scratch[1, tid]
        cz = scratch[2, tid]
        chinv = scratch[4, tid]
        cm = scratch[5, tid]
        cpt = scratch[6, tid]
        ccs = scratch[7, tid]
        crho = scratch[8, tid]
        cbal = scratch[9, tid]
        cal = scratch[10, tid]
        cvx = scratch[11, tid]
        cvy = scratch[12, tid]
        cvz = scratch[13, tid]
        cu = scratch[14, tid]
        cP = scratch[15, tid]
        cd2 = scratch[16, tid]
        ch2 = scratch[17, tid]
        cpair = iscratch[1, tid]
        ci = iscratch[0, tid]
        nc = gather_candidates(gc[g, 0], gc[g, 1], gc[g, 2], ghw[g, 0], ghw[g, 1], ghw[g, 2],
                               hg, True, child, nxt, start, count, bmin, bmax, hmax, x, y, z,
                               h, L0, L1, L2, cx, cy, cz, ci)
        if nc < 0:
            for k in range(s, e):
                if active[k]:
                    status[k] = 5
            continue
        hmax_c = hg
        for jj in range(nc):
            j = ci[jj]
            hmax_c = max(hmax_c, h[j])
            chinv[jj] = 1.0 / h[j]
            cm[jj] = m[j]
            cpt[jj] = P[j] / (omega[j] * rho[j] * rho[j])
            ccs[jj] = cs[j]
            crho[jj] = rho[j]
            cbal[jj] = balsara[j]
            cal[jj] = alpha[j]
            cvx[jj] = vx[j]
            cvy[jj] = vy[j]
            cvz[jj] = vz[j]
            cu[jj] = u[j]
            cP[jj] = P[j]
            ch2[jj] = h[j] * h[j]
        exact = images_exact(hmax_c, ghw[g, 0], ghw[g, 1], ghw[g, 2], L0, L1, L2)
        for k in range(s, e):
            if not active[k]:
                continue
            status[k] = 0
            xi = x[k]
            yi = y[k]
            zi = z[k]
            hi = h[k]
            hi2 = hi * hi
            hiinv = 1.0 / hi
            pi_term = P[k] / (omega[k] * rho[k] * rho[k])
            ci_ = cs[k]
            rhoi = rho[k]
            bi = balsara[k]
            al = alpha[k]
            vxi = vx[k]
            vyi = vy[k]
            vzi = vz[k]
            sx = 0.0
            sy = 0.0
            sz = 0.0
            sA = 0.0
            su = 0.0
            ui = u[k]
            Pi = P[k]
            vmax = 2.0 * ci_  # a particle alone still has its own sound speed
            vcd = ci_
            # pass 1: distances to every candidate (branch-free where the stored images are
            # exact, so it vectorises); pass 2: the pairs, r < max(h_i, h_j), r > 0
            distances2(xi, yi, zi, cx, cy, cz, nc, L0, L1, L2, exact, cd2)
            npair = 0
            for jj in range(nc):
                r2 = cd2[jj]
                if (r2 < hi2 or r2 < ch2[jj]) and r2 > 0.0:
                    cpair[npair] = jj
                    npair += 1
            for q_ in range(npair):
                jj = cpair[q_]
                dx = min_image(xi - cx[jj], L0)
                dy = min_image(yi - cy[jj], L1)
                dz = min_image(zi - cz[jj], L2)
                r2 = cd2[jj]
                r = math.sqrt(r2)
                rinv = 1.0 / r
                # kernel_df is 0 beyond the support, so no test on r < h
                hi4 = hiinv * hiinv
                dwi = sg * kernel_df(kind, r * hiinv) * hi4 * hi4
                hjinv = chinv[jj]
                hj4 = hjinv * hjinv
                dwj = sg * kernel_df(kind, r * hjinv) * hj4 * hj4
                ux = vxi - cvx[jj]
                uy = vyi - cvy[jj]
                uz = vzi - cvz[jj]
                w = (ux * dx + uy * dy + uz * dz) * rinv + hubble_w * r
                csum = ci_ + ccs[jj]
                wn = min(w, 0.0)
                vs = csum - 3.0 * wn
                # Pi_ij = 0 for receding pairs (wn = 0), except in the disc form, where the
                # viscosity acts on every pair so that it is a shear viscosity
                wv = w if all_pairs else wn
                visc = -0.25 * (al + cal[jj]) * (csum - beta_visc * wn) * wv \
                    / (0.5 * (rhoi + crho[jj])) * 0.5 * (bi + cbal[jj])
                vmax = max(vmax, vs)
                vcd = max(vcd, 0.5 * csum - wn)
                dwbar = 0.5 * (dwi + dwj)
                fac = cm[jj] * (pi_term * dwi + cpt[jj] * dwj + visc * dwbar) * rinv
                sx -= fac * dx
                sy -= fac * dy
                sz -= fac * dz
                sA += cm[jj] * visc * w * dwbar
                if alpha_u > 0.0:
                    rbar = 0.5 * (rhoi + crho[jj])
                    vsu = math.sqrt(abs(Pi - cP[jj]) / rbar)
                    su += cm[jj] * alpha_u * vsu * (ui - cu[jj]) / rbar * dwbar
            ax[k] = sx
            ay[k] = sy
            az[k] = sz
            dA[k] = (gamma - 1.0) * (0.5 * sA + su) / rhoi ** (gamma - 1.0)
            vsig[k] = vmax
            vsig_cd[k] = vcd
