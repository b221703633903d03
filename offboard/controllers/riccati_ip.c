/* A primal-dual interior-point method for the multiple-shooting OCP, with a stage-wise Riccati
 * recursion for the Newton step (docs/controllers.md, "The project's own solver").
 *
 * Problem (the layout of stage_grid.py):
 *   w = [x_0, v_0, x_1, v_1, ..., x_N], v_k = [u_k; s_k] the stage's inputs and slacks,
 *   z_k = [x_k; v_k] (nz = nx + nv),
 *   min f(w, p)  s.t.  x_0 = p[x0_offset .. +nx],  x_{k+1} = F_k(x_k, u_k, p),
 *                      lbc_k <= c_k(z_k, p) <= ubc_k (n_path rows per stage, linear in z_k),
 *                      lbw <= w <= ubw.
 * The bounds of x_0 are ignored (x_0 is fixed by its constraint). The path rows are handled
 * as c_k - t_k = 0 with the bounds on t_k, t_k and its multiplier eliminated from the Newton
 * system (they add C' Sigma_t C to the stage's Hessian).
 *
 * Sign conventions at the interface are CasADi's, with the rows split by kind:
 *   lam_dyn: the multipliers of [x_0 - p_x0, x_1 - F_0, ..., x_N - F_{N-1}] (nx (N + 1)),
 *   lam_c: those of the path rows (n_path N), lam_x: those of the bounds on w;
 * the Lagrangian is f + lam' g + lam_x' w. Inside, pi_k = -lam_dyn[block k] is the costate
 * (the gradient of the cost to go), z_L, z_U >= 0 the bound multipliers (lam_x = z_U - z_L),
 * y = zt_U - zt_L the path rows' multipliers.
 *
 * The derivatives come from one CasADi-generated function (riccati_ip.py builds it):
 *   rip_eval(w, p, pi_1..N) -> f, grad f (nw), F_k (nx x N), [dF_k/dz_k] (nx x nz x N,
 *   column major), the dynamics' part of the Lagrangian Hessian's stage blocks (nz x nz x N,
 *   then nx x nx at N, zero), c_k (n_path x N); the cost's Hessian and the path rows'
 *   Jacobian are constant (a quadratic cost, linear rows) and given once to rip_create.
 *
 * Each iteration: one evaluation, one Riccati recursion (with IPOPT's inertia correction: a
 * multiple of the identity added to the Hessian until every reduced input Hessian
 * R + B' P B is positive definite, which makes the reduced Hessian of the step positive
 * definite), the fraction-to-the-boundary rule and a backtracking line search on an l1 merit
 * function, with IPOPT's second-order correction of a rejected full step. The barrier follows IPOPT's monotone rule. Convergence: IPOPT's scaled optimality
 * error <= tol.
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
/* The generated derivatives compile at -O1 (they are long straight-line code that -O2 does not
 * speed up); this file is small loops over small dense blocks, which -O3 vectorises. */
#pragma GCC optimize("O3")
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef long long int rip_int;

int rip_eval(const double** arg, double** res, rip_int* iw, double* w, int mem);
int rip_eval_work(rip_int* sz_arg, rip_int* sz_res, rip_int* sz_iw, rip_int* sz_w);

enum {
    RIP_SUCCESS = 0,
    RIP_MAX_ITER = 1,
    RIP_LINE_SEARCH_FAILED = 2,
    RIP_NOT_FINITE = 3,
    RIP_REGULARISATION_FAILED = 4,
    RIP_EVAL_FAILED = 5
};

typedef struct {
    int nx, nv, n, np, x0_offset, nc;
} rip_dims;

#define BIG_BOUND 1e19
#define KAPPA_EPS 10.0
#define KAPPA_MU 0.2
#define THETA_MU 1.5
#define S_MAX 100.0
#define ETA_ARMIJO 1e-4
#define KAPPA_SIGMA 1e10
#define DELTA_FIRST 1e-4     /* IPOPT's first Hessian shift */
#define DELTA_MIN 1e-20
#define DELTA_MAX_EXACT 1e-1 /* beyond this shift, the Gauss-Newton Hessian instead */

/* one evaluation of the derivatives */
typedef struct {
    double f;
    double *grad, *F, *J, *H, *c; /* H: the Lagrangian's blocks (the cost's added to the
                                   * dynamics' after each evaluation) */
} rip_eval_out;

typedef struct {
    const double** arg;
    double** res;
    rip_int* iw;
    double* ew;
    rip_eval_out e, e_t; /* at the iterate, at the trial point */
    /* iterates: w's bound slacks and multipliers, the path rows' t, its slacks, multipliers */
    double *pi, *pi_t, *pi_new, *zl, *zu, *dw, *w_t, *sl, *su;
    double *t, *t_t, *dt, *tl, *tu, *ztl, *ztu, *y_new;
    unsigned char *has_l, *has_u, *has_tl, *has_tu;
    /* Riccati */
    double *P, *p, *K, *kk, *M, *PJ, *h, *gz, *L;
    double *gb, *gbt; /* barrier gradients of w and t */
    double *b, *r;    /* the step's right-hand side: the defects F_k - x_{k+1}, c_k - t_k */
    double *dw0, *dt0, *pi_new0, *y_new0; /* the step, kept while a correction is tried */
    const double *Hc, *C; /* the constant blocks (rip_mem) */
    double t_eval_s;       /* time spent in the evaluations, and their count */
    int n_eval;
} rip_work;

static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static double sq(double a) { return a * a; }

/* Cholesky of the n x n column-major matrix a in place (lower). 0 on success. */
static int chol(double* a, int n) {
    for (int j = 0; j < n; ++j) {
        double d = a[j + j * n];
        for (int k = 0; k < j; ++k) d -= sq(a[j + k * n]);
        if (!(d > 1e-14)) return 1;
        d = sqrt(d);
        a[j + j * n] = d;
        for (int i = j + 1; i < n; ++i) {
            double s = a[i + j * n];
            for (int k = 0; k < j; ++k) s -= a[i + k * n] * a[j + k * n];
            a[i + j * n] = s / d;
        }
    }
    return 0;
}

/* Solve L L' x = b in place (b: n x m column-major). */
static void chol_solve(const double* l, int n, double* b, int m) {
    for (int c = 0; c < m; ++c) {
        double* x = b + c * n;
        for (int i = 0; i < n; ++i) {
            double s = x[i];
            for (int k = 0; k < i; ++k) s -= l[i + k * n] * x[k];
            x[i] = s / l[i + i * n];
        }
        for (int i = n - 1; i >= 0; --i) {
            double s = x[i];
            for (int k = i + 1; k < n; ++k) s -= l[k + i * n] * x[k];
            x[i] = s / l[i + i * n];
        }
    }
}

static int all_finite(const double* a, int n) {
    for (int i = 0; i < n; ++i)
        if (!isfinite(a[i])) return 0;
    return 1;
}

static int evaluate(rip_work* m, const rip_dims* d, const double* w, const double* p,
                    const double* pi, rip_eval_out* e) {
    m->arg[0] = w;
    m->arg[1] = p;
    m->arg[2] = pi + d->nx; /* pi_1 .. pi_N */
    m->res[0] = &e->f;
    m->res[1] = e->grad;
    m->res[2] = e->F;
    m->res[3] = e->J;
    m->res[4] = e->H;
    m->res[5] = e->c;
    double t0 = now_s();
    int failed = rip_eval(m->arg, m->res, m->iw, m->ew, 0);
    m->t_eval_s += now_s() - t0;
    m->n_eval += 1;
    if (failed) return 1;
    for (int i = 0; i < d->n * (d->nx + d->nv) * (d->nx + d->nv) + d->nx * d->nx; ++i)
        e->H[i] += m->Hc[i];
    int nz = d->nx + d->nv, nw = d->n * nz + d->nx;
    if (!isfinite(e->f) || !all_finite(e->grad, nw) || !all_finite(e->F, d->nx * d->n) ||
        !all_finite(e->c, d->nc * d->n))
        return 1;
    return 0;
}

/* The l1 and max norms of the equality residuals: x_0 - p_x0, x_{k+1} - F_k and c_k - t_k. */
static void constraint_norms(const rip_dims* d, const double* w, const double* p,
                             const rip_eval_out* e, const double* t, double* l1, double* linf) {
    int nx = d->nx, nz = nx + d->nv;
    double s1 = 0, sm = 0;
    for (int i = 0; i < nx; ++i) {
        double c = fabs(w[i] - p[d->x0_offset + i]);
        s1 += c;
        sm = c > sm ? c : sm;
    }
    for (int k = 0; k < d->n; ++k)
        for (int i = 0; i < nx; ++i) {
            double c = fabs(w[(k + 1) * nz + i] - e->F[k * nx + i]);
            s1 += c;
            sm = c > sm ? c : sm;
        }
    for (int i = 0; i < d->nc * d->n; ++i) {
        double c = fabs(e->c[i] - t[i]);
        s1 += c;
        sm = c > sm ? c : sm;
    }
    *l1 = s1;
    *linf = sm;
}

/* The scaled optimality error at barrier mu (IPOPT's E_mu); pi_0 is free (x_0 is fixed). */
static double optimality_error(const rip_dims* d, rip_work* m, const double* w, const double* p,
                               const rip_eval_out* e, double mu) {
    int nx = d->nx, nz = nx + d->nv, n = d->n, nw = n * nz + nx, nc = d->nc;
    double dual = 0, sum_mult = 0, compl = 0, sum_z = 0;
    int n_mult = nx * (n + 1), n_z = 0;
    for (int k = 0; k <= n; ++k) {
        int width = k < n ? nz : nx;
        for (int i = 0; i < width; ++i) {
            int wi = k * nz + i;
            if (k == 0 && i < nx) continue; /* x_0: its stationarity defines pi_0 */
            double r = e->grad[wi] - m->zl[wi] + m->zu[wi];
            if (i < nx) r -= m->pi[k * nx + i];
            if (k < n) { /* + (dF_k/dz)' pi_{k+1} + C_k' y_k */
                const double* col = e->J + k * nx * nz + i * nx;
                for (int j = 0; j < nx; ++j) r += col[j] * m->pi[(k + 1) * nx + j];
                const double* ccol = m->C + k * nc * nz + i * nc;
                for (int j = 0; j < nc; ++j)
                    r += ccol[j] * (m->ztu[k * nc + j] - m->ztl[k * nc + j]);
            }
            if (fabs(r) > dual) dual = fabs(r);
        }
    }
    for (int i = 0; i < n_mult; ++i) sum_mult += fabs(m->pi[i]);
    for (int i = 0; i < n * nc; ++i) sum_mult += fabs(m->ztu[i] - m->ztl[i]);
    n_mult += n * nc;
    for (int i = nx; i < nw; ++i) {
        if (m->has_l[i]) {
            compl = fmax(compl, fabs(m->sl[i] * m->zl[i] - mu));
            sum_z += m->zl[i];
            ++n_z;
        }
        if (m->has_u[i]) {
            compl = fmax(compl, fabs(m->su[i] * m->zu[i] - mu));
            sum_z += m->zu[i];
            ++n_z;
        }
    }
    for (int i = 0; i < n * nc; ++i) {
        if (m->has_tl[i]) {
            compl = fmax(compl, fabs(m->tl[i] * m->ztl[i] - mu));
            sum_z += m->ztl[i];
            ++n_z;
        }
        if (m->has_tu[i]) {
            compl = fmax(compl, fabs(m->tu[i] * m->ztu[i] - mu));
            sum_z += m->ztu[i];
            ++n_z;
        }
    }
    double l1, linf;
    constraint_norms(d, w, p, e, m->t, &l1, &linf);
    double s_d = (sum_mult + sum_z) / (double)(n_mult + n_z > 0 ? n_mult + n_z : 1);
    s_d = (s_d > S_MAX ? s_d : S_MAX) / S_MAX;
    double s_c = n_z > 0 ? sum_z / n_z : 0.0;
    s_c = (s_c > S_MAX ? s_c : S_MAX) / S_MAX;
    double err = dual / s_d;
    if (linf > err) err = linf;
    if (compl / s_c > err) err = compl / s_c;
    return err;
}

static double sigma_w(const rip_work* m, int wi) {
    double s = 0.0;
    if (m->has_l[wi]) s += m->zl[wi] / m->sl[wi];
    if (m->has_u[wi]) s += m->zu[wi] / m->su[wi];
    return s;
}

static double sigma_t(const rip_work* m, int i) {
    double s = 0.0;
    if (m->has_tl[i]) s += m->ztl[i] / m->tl[i];
    if (m->has_tu[i]) s += m->ztu[i] / m->tu[i];
    return s;
}

/* The Newton step's Riccati recursion with the Hessian shifted by delta. 0 on success. */
static int riccati(const rip_dims* d, rip_work* m, const double* w, const double* p, double delta,
                   int gauss_newton) {
    int nx = d->nx, nv = d->nv, nz = nx + nv, n = d->n, nc = d->nc;
    const rip_eval_out* e = &m->e;
    const double* Hs = gauss_newton ? m->Hc : e->H;
    double* P = m->P + n * nx * nx; /* P_N, p_N */
    double* pv = m->p + n * nx;
    const double* HN = Hs + n * nz * nz;
    for (int j = 0; j < nx; ++j) {
        for (int i = 0; i < nx; ++i) P[i + j * nx] = HN[i + j * nx];
        int wi = n * nz + j;
        P[j + j * nx] += delta + sigma_w(m, wi);
        pv[j] = m->gb[wi];
    }
    for (int k = n - 1; k >= 0; --k) {
        const double* Pn = m->P + (k + 1) * nx * nx;
        const double* pn = m->p + (k + 1) * nx;
        const double* J = e->J + k * nx * nz;
        const double* H = Hs + k * nz * nz;
        const double* C = m->C + k * nc * nz;
        double* M = m->M;
        /* PJ = P_{k+1} J (nx x nz) */
        for (int c = 0; c < nz; ++c)
            for (int i = 0; i < nx; ++i) {
                double s = 0;
                for (int j = 0; j < nx; ++j) s += Pn[i + j * nx] * J[j + c * nx];
                m->PJ[i + c * nx] = s;
            }
        /* M = H + J' P J + C' Sigma_t C + diag(Sigma_w + delta) */
        for (int c = 0; c < nz; ++c)
            for (int r = c; r < nz; ++r) {
                double s = H[r + c * nz];
                for (int j = 0; j < nx; ++j) s += J[j + r * nx] * m->PJ[j + c * nx];
                for (int j = 0; j < nc; ++j)
                    s += C[j + r * nc] * sigma_t(m, k * nc + j) * C[j + c * nc];
                M[r + c * nz] = s;
                M[c + r * nz] = s;
            }
        for (int i = 0; i < nz; ++i) {
            int wi = k * nz + i;
            M[i + i * nz] += delta + ((k == 0 && i < nx) ? 0.0 : sigma_w(m, wi));
        }
        /* h = P b + p, b = F_k - x_{k+1} (the defect);
         * gz = gb_k + J' h + C' (gb_t + Sigma_t (c - t)) */
        for (int i = 0; i < nx; ++i) {
            double s = pn[i];
            for (int j = 0; j < nx; ++j) s += Pn[i + j * nx] * m->b[k * nx + j];
            m->h[i] = s;
        }
        for (int c = 0; c < nz; ++c) {
            double s = m->gb[k * nz + c];
            for (int j = 0; j < nx; ++j) s += J[j + c * nx] * m->h[j];
            for (int j = 0; j < nc; ++j) {
                int ci = k * nc + j;
                s += C[j + c * nc] * (m->gbt[ci] + sigma_t(m, ci) * m->r[ci]);
            }
            m->gz[c] = s;
        }
        /* Rb = M_vv (Cholesky), K = -Rb^-1 M_vx, kk = -Rb^-1 g_v */
        double* L = m->L;
        for (int c = 0; c < nv; ++c)
            for (int r = 0; r < nv; ++r) L[r + c * nv] = M[(nx + r) + (nx + c) * nz];
        if (chol(L, nv)) return 1;
        double* K = m->K + k * nv * nx;
        double* kk = m->kk + k * nv;
        for (int c = 0; c < nx; ++c)
            for (int r = 0; r < nv; ++r) K[r + c * nv] = -M[(nx + r) + c * nz];
        chol_solve(L, nv, K, nx);
        for (int r = 0; r < nv; ++r) kk[r] = -m->gz[nx + r];
        chol_solve(L, nv, kk, 1);
        /* P_k = M_xx + M_xv K, p_k = g_x + M_xv kk */
        double* Pk = m->P + k * nx * nx;
        double* pk = m->p + k * nx;
        for (int c = 0; c < nx; ++c)
            for (int r = c; r < nx; ++r) {
                double s = M[r + c * nz];
                for (int j = 0; j < nv; ++j) s += M[r + (nx + j) * nz] * K[j + c * nv];
                Pk[r + c * nx] = s;
                Pk[c + r * nx] = s;
            }
        for (int r = 0; r < nx; ++r) {
            double s = m->gz[r];
            for (int j = 0; j < nv; ++j) s += M[r + (nx + j) * nz] * kk[j];
            pk[r] = s;
        }
    }
    /* forward: dx_0 = p_x0 - x_0, dv_k = K dx_k + kk, dx_{k+1} = A dx + B dv + b,
     * pi = P dx + p, dt = C dz + (c - t), y = gb_t + Sigma_t dt */
    for (int i = 0; i < nx; ++i) m->dw[i] = p[d->x0_offset + i] - w[i];
    for (int k = 0; k <= n; ++k) {
        double* dx = m->dw + k * nz;
        const double* Pk = m->P + k * nx * nx;
        const double* pk = m->p + k * nx;
        for (int i = 0; i < nx; ++i) {
            double s = pk[i];
            for (int j = 0; j < nx; ++j) s += Pk[i + j * nx] * dx[j];
            m->pi_new[k * nx + i] = s;
        }
        if (k == n) break;
        const double* K = m->K + k * nv * nx;
        const double* kk = m->kk + k * nv;
        double* dv = dx + nx;
        for (int r = 0; r < nv; ++r) {
            double s = kk[r];
            for (int c = 0; c < nx; ++c) s += K[r + c * nv] * dx[c];
            dv[r] = s;
        }
        const double* J = e->J + k * nx * nz;
        double* dxn = m->dw + (k + 1) * nz;
        for (int i = 0; i < nx; ++i) {
            double s = m->b[k * nx + i];
            for (int c = 0; c < nz; ++c) s += J[i + c * nx] * dx[c];
            dxn[i] = s;
        }
        const double* C = m->C + k * nc * nz;
        for (int j = 0; j < nc; ++j) {
            int ci = k * nc + j;
            double s = m->r[ci];
            for (int c = 0; c < nz; ++c) s += C[j + c * nc] * dx[c];
            m->dt[ci] = s;
            m->y_new[ci] = m->gbt[ci] + sigma_t(m, ci) * s;
        }
    }
    int nw = n * nz + nx;
    return all_finite(m->dw, nw) && all_finite(m->pi_new, (n + 1) * nx) &&
                   all_finite(m->dt, n * nc)
               ? 0
               : 2;
}

/* The right-hand side of the step: the defects at (w, t) with evaluation e, plus those at a
 * trial point (w2, t2, e2) if given (IPOPT's second-order correction). */
static void set_rhs(const rip_dims* d, rip_work* m, const double* w, const double* t,
                    const rip_eval_out* e, const double* w2, const double* t2,
                    const rip_eval_out* e2) {
    int nx = d->nx, nz = nx + d->nv;
    for (int k = 0; k < d->n; ++k)
        for (int i = 0; i < nx; ++i) {
            double b = e->F[k * nx + i] - w[(k + 1) * nz + i];
            if (e2) b += e2->F[k * nx + i] - w2[(k + 1) * nz + i];
            m->b[k * nx + i] = b;
        }
    for (int i = 0; i < d->n * d->nc; ++i) m->r[i] = e->c[i] - t[i] + (e2 ? e2->c[i] - t2[i] : 0.0);
}

/* One bound of a variable: its slack s > 0 (the distance to the bound), its multiplier z and
 * the slack's change ds along the step. The bound multiplier's step of the primal-dual system,
 * dz = mu / s - z - (z / s) ds. */
static double bound_dz(double s, double z, double ds, double mu) { return mu / s - z - z / s * ds; }

/* Shrink a_pr and a_du to keep the slack and the multiplier a fraction tau inside zero. */
static void bound_step(double s, double z, double ds, double mu, double tau, double* a_pr,
                       double* a_du) {
    if (ds < 0 && -tau * s / ds < *a_pr) *a_pr = -tau * s / ds;
    double dz = bound_dz(s, z, ds, mu);
    if (dz < 0 && -tau * z / dz < *a_du) *a_du = -tau * z / dz;
}

/* The multiplier after the dual step a_du, with the bound's new slack s_new, kept within
 * IPOPT's kappa_sigma band of mu / s_new. */
static double bound_update(double s, double z, double ds, double mu, double a_du, double s_new) {
    z += a_du * bound_dz(s, z, ds, mu);
    return fmax(fmin(z, KAPPA_SIGMA * mu / s_new), mu / (KAPPA_SIGMA * s_new));
}

/* The largest primal step in (0, 1] that keeps w and t a fraction tau inside their bounds,
 * and the same for the bound multipliers' step (a_du). A lower bound's slack changes by
 * +dw, an upper bound's by -dw. */
static void step_to_boundary(const rip_dims* d, const rip_work* m, double mu, double tau,
                             double* a_pr_out, double* a_du_out) {
    int nx = d->nx, nw = d->n * (nx + d->nv) + nx, nct = d->n * d->nc;
    double a_pr = 1.0, a_du = 1.0;
    for (int i = nx; i < nw; ++i) {
        if (m->has_l[i]) bound_step(m->sl[i], m->zl[i], m->dw[i], mu, tau, &a_pr, &a_du);
        if (m->has_u[i]) bound_step(m->su[i], m->zu[i], -m->dw[i], mu, tau, &a_pr, &a_du);
    }
    for (int i = 0; i < nct; ++i) {
        if (m->has_tl[i]) bound_step(m->tl[i], m->ztl[i], m->dt[i], mu, tau, &a_pr, &a_du);
        if (m->has_tu[i]) bound_step(m->tu[i], m->ztu[i], -m->dt[i], mu, tau, &a_pr, &a_du);
    }
    *a_pr_out = a_pr, *a_du_out = a_du;
}

/* The l1 merit function of the barrier problem. */
static double merit(const rip_dims* d, const rip_work* m, const rip_eval_out* e, const double* w,
                    const double* t, const double* p, const double* lbw, const double* ubw,
                    const double* lbc, const double* ubc, double mu, double nu_pen) {
    int nw = d->n * (d->nx + d->nv) + d->nx;
    double phi = e->f;
    for (int i = d->nx; i < nw; ++i) {
        if (m->has_l[i]) phi -= mu * log(w[i] - lbw[i]);
        if (m->has_u[i]) phi -= mu * log(ubw[i] - w[i]);
    }
    for (int i = 0; i < d->n * d->nc; ++i) {
        if (m->has_tl[i]) phi -= mu * log(t[i] - lbc[i]);
        if (m->has_tu[i]) phi -= mu * log(ubc[i] - t[i]);
    }
    double l1, linf;
    constraint_norms(d, w, p, e, t, &l1, &linf);
    return phi + nu_pen * l1;
}

/* Move v inside [l, u] by IPOPT's bound_push rule; has_l/has_u: which bounds are finite. */
static double pushed(double v, double l, double u, int has_l, int has_u, double push) {
    double pl = push * (fabs(l) > 1.0 ? fabs(l) : 1.0);
    double pu = push * (fabs(u) > 1.0 ? fabs(u) : 1.0);
    if (has_l && has_u) {
        double half = 0.5 * (u - l);
        pl = pl < half * push ? pl : half * push;
        pu = pu < half * push ? pu : half * push;
        if (!(pl > 0)) pl = pu = 0.5 * (u - l);
    }
    if (has_l && v < l + pl) v = l + pl;
    if (has_u && v > u - pu) v = u - pu;
    return v;
}

/* The sizes of rip_solve's dims, opts and out arrays and the interface's version, which the
 * caller checks. */
#define RIP_N_DIMS 6
#define RIP_N_OPTS 5
#define RIP_N_OUT 10
#define RIP_INTERFACE_VERSION 3 /* 2: a memory handle made once by rip_create; 3: the constant
                                  * blocks given to rip_create */
int rip_interface(int* sizes) {
    sizes[0] = RIP_N_DIMS, sizes[1] = RIP_N_OPTS, sizes[2] = RIP_N_OUT;
    sizes[3] = RIP_INTERFACE_VERSION;
    return 0;
}

/* The memory of one solver instance, allocated once (rip_create) and reused by every call. */
typedef struct {
    int dims[RIP_N_DIMS];
    double* block;
    rip_int* iw;
    const double** arg;
    double** res;
    unsigned char* flags;
    size_t n_flags;
    double *Hc, *C; /* the constant blocks: the cost's Hessian, the path rows' Jacobian */
} rip_mem;

static size_t block_doubles(const rip_dims* d, rip_int sz_w) {
    int nx = d->nx, nv = d->nv, nz = nx + d->nv, n = d->n, nw = n * nz + nx, ng = nx * (n + 1);
    size_t nct = (size_t)d->nc * n;
    size_t n_eval = (size_t)nw + (size_t)nx * n + (size_t)n * nx * nz +
                    (size_t)n * nz * nz + (size_t)nx * nx + nct;
    return (size_t)sz_w + 2 * n_eval + 3 * (size_t)ng + 7 * (size_t)nw + 9 * nct +
           (size_t)(n + 1) * nx * nx + (size_t)(n + 1) * nx + (size_t)n * nv * nx + (size_t)n * nv +
           (size_t)nz * nz + (size_t)nx * nz + (size_t)nx + (size_t)nz + (size_t)nv * nv +
           (size_t)nx * n + (size_t)nw + (size_t)ng + 3 * nct + 16;
}

void rip_free(void* handle) {
    rip_mem* mem = (rip_mem*)handle;
    if (!mem) return;
    free(mem->block), free(mem->iw), free(mem->arg), free(mem->res), free(mem->flags);
    free(mem->Hc), free(mem->C);
    free(mem);
}

/* dims: [nx, nv, N, np, x0_offset, n_path]; hess_cost: the cost's Hessian blocks (constant,
 * N nz x nz, then nx x nx, column major); jac_path: the path rows' Jacobian blocks (constant,
 * N n_path x nz). Both are copied. NULL when out of memory. */
void* rip_create(const int* dims, const double* hess_cost, const double* jac_path) {
    rip_mem* mem = (rip_mem*)calloc(1, sizeof(rip_mem));
    if (!mem) return NULL;
    memcpy(mem->dims, dims, sizeof(mem->dims));
    rip_dims d = {dims[0], dims[1], dims[2], dims[3], dims[4], dims[5]};
    int nw = d.n * (d.nx + d.nv) + d.nx;
    rip_int sz_arg, sz_res, sz_iw, sz_w;
    rip_eval_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    mem->n_flags = 2 * (size_t)nw + 2 * (size_t)d.nc * d.n + 1;
    mem->block = (double*)calloc(block_doubles(&d, sz_w), sizeof(double));
    mem->iw = (rip_int*)calloc((size_t)sz_iw + 1, sizeof(rip_int));
    mem->arg = (const double**)calloc((size_t)sz_arg + 1, sizeof(double*));
    mem->res = (double**)calloc((size_t)sz_res + 1, sizeof(double*));
    mem->flags = (unsigned char*)calloc(mem->n_flags, 1);
    size_t n_hc = (size_t)d.n * (d.nx + d.nv) * (d.nx + d.nv) + (size_t)d.nx * d.nx;
    size_t n_jc = (size_t)d.n * d.nc * (d.nx + d.nv);
    mem->Hc = (double*)calloc(n_hc, sizeof(double));
    mem->C = (double*)calloc(n_jc + 1, sizeof(double));
    if (!mem->block || !mem->iw || !mem->arg || !mem->res || !mem->flags || !mem->Hc || !mem->C) {
        rip_free(mem);
        return NULL;
    }
    memcpy(mem->Hc, hess_cost, n_hc * sizeof(double));
    if (n_jc) memcpy(mem->C, jac_path, n_jc * sizeof(double));
    return mem;
}

/* opts: [tol, mu_init, bound_push, max_iter, warm];
 * out: [f, iterations, status, final mu, largest regularisation, line-search backtracks,
 *       seconds in the derivatives' evaluations, their count, Gauss-Newton iterations,
 *       accepted second-order corrections]. */
int rip_solve(void* handle, const double* opts, const double* p, const double* lbw,
              const double* ubw, const double* lbc, const double* ubc, double* w,
              double* lam_dyn, double* lam_c, double* lam_x, double* g_dyn, double* c_out,
              double* out) {
    rip_mem* mem = (rip_mem*)handle;
    const int* dims_in = mem->dims;
    rip_dims d = {dims_in[0], dims_in[1], dims_in[2], dims_in[3], dims_in[4], dims_in[5]};
    int nx = d.nx, nv = d.nv, nz = nx + nv, n = d.n, nw = n * nz + nx, ng = nx * (n + 1);
    int nct = d.nc * n;
    double tol = opts[0], mu = opts[1], push = opts[2];
    int max_iter = (int)opts[3], warm = opts[4] != 0.0;
    int status = RIP_MAX_ITER, iter = 0, backtracks = 0, n_gauss_newton = 0, n_corrections = 0;
    double delta_last = 0.0, nu_pen = 1.0;
    out[4] = 0.0;

    rip_int sz_arg, sz_res, sz_iw, sz_w;
    rip_eval_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    double* block = mem->block;
    rip_int* iw = mem->iw;
    const double** arg = mem->arg;
    double** res = mem->res;
    unsigned char* flags = mem->flags;
    memset(flags, 0, mem->n_flags);
    rip_work m;
    double* q = block;
#define TAKE(ptr, count) ((ptr) = q, q += (count))
    m.arg = arg, m.res = res, m.iw = iw;
    m.t_eval_s = 0.0, m.n_eval = 0;
    m.Hc = mem->Hc, m.C = mem->C;
    TAKE(m.ew, (size_t)sz_w);
    rip_eval_out* evals[2] = {&m.e, &m.e_t};
    for (int i = 0; i < 2; ++i) {
        rip_eval_out* e = evals[i];
        TAKE(e->grad, nw), TAKE(e->F, nx * n), TAKE(e->J, n * nx * nz);
        TAKE(e->H, n * nz * nz + nx * nx), TAKE(e->c, nct);
    }
    TAKE(m.pi, ng), TAKE(m.pi_t, ng), TAKE(m.pi_new, ng);
    TAKE(m.zl, nw), TAKE(m.zu, nw), TAKE(m.dw, nw), TAKE(m.w_t, nw), TAKE(m.sl, nw);
    TAKE(m.su, nw), TAKE(m.gb, nw);
    TAKE(m.t, nct), TAKE(m.t_t, nct), TAKE(m.dt, nct), TAKE(m.tl, nct), TAKE(m.tu, nct);
    TAKE(m.ztl, nct), TAKE(m.ztu, nct), TAKE(m.y_new, nct);
    TAKE(m.gbt, nct), TAKE(m.b, nx * n), TAKE(m.r, nct);
    TAKE(m.dw0, nw), TAKE(m.dt0, nct), TAKE(m.pi_new0, ng), TAKE(m.y_new0, nct);
    TAKE(m.P, (n + 1) * nx * nx), TAKE(m.p, (n + 1) * nx), TAKE(m.K, n * nv * nx);
    TAKE(m.kk, n * nv), TAKE(m.M, nz * nz), TAKE(m.PJ, nx * nz), TAKE(m.h, nx), TAKE(m.gz, nz);
    TAKE(m.L, nv * nv);
#undef TAKE
    m.has_l = flags, m.has_u = flags + nw, m.has_tl = flags + 2 * nw, m.has_tu = flags + 2 * nw + nct;
    memset(m.zl, 0, sizeof(double) * (size_t)nw);
    memset(m.zu, 0, sizeof(double) * (size_t)nw);

    /* the start: x_0 fixed, the rest pushed inside its bounds */
    for (int i = 0; i < nx; ++i) w[i] = p[d.x0_offset + i];
    for (int i = nx; i < nw; ++i) {
        m.has_l[i] = lbw[i] > -BIG_BOUND, m.has_u[i] = ubw[i] < BIG_BOUND;
        w[i] = pushed(w[i], lbw[i], ubw[i], m.has_l[i], m.has_u[i], push);
        if (m.has_l[i]) m.sl[i] = w[i] - lbw[i];
        if (m.has_u[i]) m.su[i] = ubw[i] - w[i];
    }
    for (int i = 0; i < ng; ++i) m.pi[i] = warm ? -lam_dyn[i] : 0.0;
    for (int i = nx; i < nw; ++i) {
        double lx = warm ? lam_x[i] : 0.0;
        m.zl[i] = m.has_l[i] ? (warm ? fmax(-lx, mu / m.sl[i]) : 1.0) : 0.0;
        m.zu[i] = m.has_u[i] ? (warm ? fmax(lx, mu / m.su[i]) : 1.0) : 0.0;
    }
    if (evaluate(&m, &d, w, p, m.pi, &m.e)) {
        status = RIP_EVAL_FAILED;
        goto done;
    }
    for (int i = 0; i < nct; ++i) {
        m.has_tl[i] = lbc[i] > -BIG_BOUND, m.has_tu[i] = ubc[i] < BIG_BOUND;
        m.t[i] = pushed(m.e.c[i], lbc[i], ubc[i], m.has_tl[i], m.has_tu[i], push);
        if (m.has_tl[i]) m.tl[i] = m.t[i] - lbc[i];
        if (m.has_tu[i]) m.tu[i] = ubc[i] - m.t[i];
        double lc = warm ? lam_c[i] : 0.0;
        m.ztl[i] = m.has_tl[i] ? (warm ? fmax(-lc, mu / m.tl[i]) : 1.0) : 0.0;
        m.ztu[i] = m.has_tu[i] ? (warm ? fmax(lc, mu / m.tu[i]) : 1.0) : 0.0;
    }
    for (iter = 0;; ++iter) {
        if (optimality_error(&d, &m, w, p, &m.e, 0.0) <= tol) {
            status = RIP_SUCCESS;
            break;
        }
        if (iter >= max_iter) {
            status = RIP_MAX_ITER;
            break;
        }
        while (mu > tol / 10.0 && optimality_error(&d, &m, w, p, &m.e, mu) <= KAPPA_EPS * mu)
            mu = fmax(tol / 10.0, fmin(KAPPA_MU * mu, pow(mu, THETA_MU)));
        /* the barrier gradients */
        for (int i = 0; i < nw; ++i) {
            double g = m.e.grad[i];
            if (i >= nx) {
                if (m.has_l[i]) g -= mu / m.sl[i];
                if (m.has_u[i]) g += mu / m.su[i];
            }
            m.gb[i] = g;
        }
        for (int i = 0; i < nct; ++i) {
            double g = 0.0;
            if (m.has_tl[i]) g -= mu / m.tl[i];
            if (m.has_tu[i]) g += mu / m.tu[i];
            m.gbt[i] = g;
        }
        /* the Newton step: the exact Hessian if the reduced Hessian is positive definite or
         * becomes so with a small shift (IPOPT's inertia correction, the shift remembered
         * between iterations); else the cost's Hessian alone (Gauss-Newton: positive
         * definite with the input weights, so a descent direction far from the optimum, where
         * the costates times the dynamics' curvature make the exact one strongly indefinite) */
        double delta = 0.0;
        int gauss_newton = 0;
        set_rhs(&d, &m, w, m.t, &m.e, NULL, NULL, NULL);
        int rc = riccati(&d, &m, w, p, 0.0, 0);
        if (rc == 1) {
            delta = delta_last > 0.0 ? fmax(DELTA_MIN, delta_last / 3.0) : DELTA_FIRST;
            while (delta <= DELTA_MAX_EXACT && (rc = riccati(&d, &m, w, p, delta, 0)) == 1)
                delta *= delta_last > 0.0 ? 8.0 : 100.0;
            if (rc == 0) {
                delta_last = delta;
            } else {
                gauss_newton = 1, ++n_gauss_newton;
                delta = 0.0;
                while ((rc = riccati(&d, &m, w, p, delta, 1)) == 1) {
                    delta = delta > 0.0 ? 8.0 * delta : DELTA_FIRST;
                    if (delta > 1e20) break;
                }
            }
        }
        if (rc != 0) {
            status = rc == 1 ? RIP_REGULARISATION_FAILED : RIP_NOT_FINITE;
            break;
        }
        if (delta > out[4]) out[4] = delta;
        /* fraction to the boundary, primal (w and t) and dual (their bound multipliers) */
        double tau = fmax(0.99, 1.0 - mu);
        double a_pr, a_du;
        step_to_boundary(&d, &m, mu, tau, &a_pr, &a_du);
        /* backtracking on the l1 merit function of the barrier problem */
        double mult_max = 0.0;
        for (int i = 0; i < ng; ++i) mult_max = fmax(mult_max, fabs(m.pi_new[i]));
        for (int i = 0; i < nct; ++i) mult_max = fmax(mult_max, fabs(m.y_new[i]));
        if (nu_pen < 1.1 * mult_max) nu_pen = fmax(1.5 * mult_max, 2.0 * nu_pen);
        double l1, linf;
        constraint_norms(&d, w, p, &m.e, m.t, &l1, &linf);
        double slope = -nu_pen * l1;
        for (int i = 0; i < nw; ++i) slope += m.gb[i] * m.dw[i];
        for (int i = 0; i < nct; ++i) slope += m.gbt[i] * m.dt[i];
        double phi0 = merit(&d, &m, &m.e, w, m.t, p, lbw, ubw, lbc, ubc, mu, nu_pen);
        double alpha = a_pr;
        int accepted = 0;
        for (int ls = 0; ls < 30; ++ls) {
            for (int i = 0; i < nw; ++i) m.w_t[i] = w[i] + alpha * m.dw[i];
            for (int i = 0; i < nct; ++i) m.t_t[i] = m.t[i] + alpha * m.dt[i];
            for (int i = 0; i < ng; ++i) m.pi_t[i] = m.pi[i] + alpha * (m.pi_new[i] - m.pi[i]);
            int evaluated = evaluate(&m, &d, m.w_t, p, m.pi_t, &m.e_t) == 0;
            if (evaluated) {
                double phi = merit(&d, &m, &m.e_t, m.w_t, m.t_t, p, lbw, ubw, lbc, ubc, mu, nu_pen);
                if (isfinite(phi) &&
                    (phi <= phi0 + ETA_ARMIJO * alpha * (slope < 0 ? slope : 0) ||
                     fabs(phi - phi0) <= 1e-12 * fmax(1.0, fabs(phi0)))) {
                    accepted = 1;
                    break;
                }
            }
            if (ls == 0 && evaluated) {
                /* IPOPT's second-order correction of a rejected first trial: the same system
                 * with the trial point's defects added to the right-hand side (the step the
                 * constraints' curvature took off the linearisation, the Maratos effect) */
                memcpy(m.dw0, m.dw, sizeof(double) * (size_t)nw);
                memcpy(m.dt0, m.dt, sizeof(double) * (size_t)nct);
                memcpy(m.pi_new0, m.pi_new, sizeof(double) * (size_t)ng);
                memcpy(m.y_new0, m.y_new, sizeof(double) * (size_t)nct);
                double a_soc = 0.0, a_du_soc = 0.0;
                set_rhs(&d, &m, w, m.t, &m.e, m.w_t, m.t_t, &m.e_t);
                if (riccati(&d, &m, w, p, delta, gauss_newton) == 0) {
                    step_to_boundary(&d, &m, mu, tau, &a_soc, &a_du_soc);
                    for (int i = 0; i < nw; ++i) m.w_t[i] = w[i] + a_soc * m.dw[i];
                    for (int i = 0; i < nct; ++i) m.t_t[i] = m.t[i] + a_soc * m.dt[i];
                    for (int i = 0; i < ng; ++i)
                        m.pi_t[i] = m.pi[i] + a_soc * (m.pi_new[i] - m.pi[i]);
                    if (evaluate(&m, &d, m.w_t, p, m.pi_t, &m.e_t) == 0) {
                        double phi =
                            merit(&d, &m, &m.e_t, m.w_t, m.t_t, p, lbw, ubw, lbc, ubc, mu, nu_pen);
                        if (isfinite(phi) && phi <= phi0 + ETA_ARMIJO * alpha * (slope < 0 ? slope : 0)) {
                            accepted = 1, ++n_corrections;
                            alpha = a_soc, a_du = a_du_soc;
                            break;
                        }
                    }
                }
                memcpy(m.dw, m.dw0, sizeof(double) * (size_t)nw);
                memcpy(m.dt, m.dt0, sizeof(double) * (size_t)nct);
                memcpy(m.pi_new, m.pi_new0, sizeof(double) * (size_t)ng);
                memcpy(m.y_new, m.y_new0, sizeof(double) * (size_t)nct);
            }
            alpha *= 0.5;
            ++backtracks;
        }
        if (!accepted) {
            status = RIP_LINE_SEARCH_FAILED;
            break;
        }
        /* accept: the trial point and its evaluation become the current ones; the bound
         * multipliers take the dual step, kept within IPOPT's kappa_sigma band of mu / s */
        for (int i = nx; i < nw; ++i) {
            if (m.has_l[i]) {
                double s_new = m.w_t[i] - lbw[i];
                m.zl[i] = bound_update(m.sl[i], m.zl[i], m.dw[i], mu, a_du, s_new);
                m.sl[i] = s_new;
            }
            if (m.has_u[i]) {
                double s_new = ubw[i] - m.w_t[i];
                m.zu[i] = bound_update(m.su[i], m.zu[i], -m.dw[i], mu, a_du, s_new);
                m.su[i] = s_new;
            }
        }
        for (int i = 0; i < nct; ++i) {
            m.t[i] = m.t_t[i];
            if (m.has_tl[i]) {
                double s_new = m.t[i] - lbc[i];
                m.ztl[i] = bound_update(m.tl[i], m.ztl[i], m.dt[i], mu, a_du, s_new);
                m.tl[i] = s_new;
            }
            if (m.has_tu[i]) {
                double s_new = ubc[i] - m.t[i];
                m.ztu[i] = bound_update(m.tu[i], m.ztu[i], -m.dt[i], mu, a_du, s_new);
                m.tu[i] = s_new;
            }
        }
        memcpy(w, m.w_t, sizeof(double) * (size_t)nw);
        double* tmp = m.pi;
        m.pi = m.pi_t, m.pi_t = tmp;
        rip_eval_out swap = m.e;
        m.e = m.e_t, m.e_t = swap;
    }

done:
    if (status != RIP_EVAL_FAILED) {
        /* pi_0 from x_0's stationarity: pi_0 = grad_x0 + A_0' pi_1 + C_0,x' y_0 */
        for (int i = 0; i < nx; ++i) {
            double s = m.e.grad[i];
            const double* col = m.e.J + i * nx;
            for (int j = 0; j < nx; ++j) s += col[j] * m.pi[nx + j];
            const double* ccol = m.C + i * d.nc;
            for (int j = 0; j < d.nc; ++j) s += ccol[j] * (m.ztu[j] - m.ztl[j]);
            m.pi[i] = s;
        }
        for (int i = 0; i < ng; ++i) lam_dyn[i] = -m.pi[i];
        for (int i = 0; i < nct; ++i) lam_c[i] = m.ztu[i] - m.ztl[i];
        for (int i = 0; i < nw; ++i) lam_x[i] = m.zu[i] - m.zl[i];
        for (int i = 0; i < nx; ++i) g_dyn[i] = w[i] - p[d.x0_offset + i];
        for (int k = 0; k < n; ++k)
            for (int i = 0; i < nx; ++i) g_dyn[(k + 1) * nx + i] = w[(k + 1) * nz + i] - m.e.F[k * nx + i];
        memcpy(c_out, m.e.c, sizeof(double) * (size_t)nct);
        out[0] = m.e.f;
    } else {
        out[0] = NAN;
    }
    out[1] = iter;
    out[2] = status;
    out[3] = mu;
    out[5] = backtracks;
    out[6] = m.t_eval_s;
    out[7] = m.n_eval;
    out[8] = n_gauss_newton;
    out[9] = n_corrections;
    return status;
}
