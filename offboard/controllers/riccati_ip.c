/* A primal-dual interior-point method for the multiple-shooting OCP, with a stage-wise Riccati
 * recursion for the Newton step (docs/controllers.md, "The project's own solver").
 *
 * Problem (the layout of stage_grid.py without slacks or path rows):
 *   w = [x_0, u_0, x_1, u_1, ..., x_N], z_k = [x_k; u_k] (nz = nx + nu),
 *   min f(w, p)  s.t.  x_0 = p[x0_offset .. +nx],  x_{k+1} = F_k(x_k, u_k, p),  lbw <= w <= ubw.
 * The bounds of x_0 are ignored (x_0 is fixed by its constraint). CasADi's sign conventions are
 * used at the interface: g = [x_0 - p_x0, x_1 - F_0, ..., x_N - F_{N-1}], Lagrangian
 * f + lam_g' g + lam_x' w. Inside, pi_k = -lam_g[block k] is the costate (the gradient of the
 * cost to go), and z_L, z_U >= 0 are the bound multipliers (lam_x = z_U - z_L).
 *
 * The derivatives come from one CasADi-generated function (riccati_ip.py builds it):
 *   rip_eval(w, p, pi_1..N) -> f, grad f (nw), F_k (nx x N), [A_k B_k] (nx x nz x N, column
 *   major), the Lagrangian Hessian's stage blocks (nz x nz x N, then nx x nx at N).
 *
 * Each iteration: one evaluation, one Riccati recursion (with IPOPT's inertia correction: a
 * multiple of the identity added to the Hessian until every reduced input Hessian
 * R + B' P B is positive definite, which makes the reduced Hessian of the step positive
 * definite), a fraction-to-the-boundary rule and a backtracking line search on an l1 merit
 * function. The barrier follows IPOPT's monotone rule. Convergence is IPOPT's scaled
 * optimality error <= tol.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef long long int rip_int;

int rip_eval(const double** arg, double** res, rip_int* iw, double* w, int mem);
int rip_eval_work(rip_int* sz_arg, rip_int* sz_res, rip_int* sz_iw, rip_int* sz_w);

enum {
    RIP_SUCCESS = 0,
    RIP_MAX_ITER = 1,
    RIP_LINE_SEARCH_FAILED = 2,
    RIP_NOT_FINITE = 3,
    RIP_REGULARISATION_FAILED = 4,
    RIP_EVAL_FAILED = 5,
    RIP_NO_MEMORY = 6
};

/* opts: tol, mu_init, bound_push, max_iter, warm (1: use lam_g, lam_x as the start) */
typedef struct {
    int nx, nu, n, np, x0_offset;
} rip_dims;

#define BIG_BOUND 1e19
#define KAPPA_EPS 10.0
#define KAPPA_MU 0.2
#define THETA_MU 1.5
#define S_MAX 100.0
#define ETA_ARMIJO 1e-4
#define KAPPA_SIGMA 1e10

typedef struct {
    /* evaluation */
    const double** arg;
    double** res;
    rip_int* iw;
    double* ew;
    /* per-evaluation results (current and trial) */
    double *grad, *F, *J, *H, *grad_t, *F_t, *J_t, *H_t;
    double f, f_t;
    /* iterates */
    double *pi, *pi_t, *pi_new, *zl, *zu, *dw, *w_t, *sl, *su;
    unsigned char *has_l, *has_u;
    /* Riccati */
    double *P, *p, *K, *kk, *M, *PJ, *h, *gz, *L;
    double *gb; /* barrier gradient */
} rip_work;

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
                    const double* pi, double* f, double* grad, double* F, double* J, double* H) {
    m->arg[0] = w;
    m->arg[1] = p;
    m->arg[2] = pi + d->nx; /* pi_1 .. pi_N */
    m->res[0] = f;
    m->res[1] = grad;
    m->res[2] = F;
    m->res[3] = J;
    m->res[4] = H;
    if (rip_eval(m->arg, m->res, m->iw, m->ew, 0)) return 1;
    int nz = d->nx + d->nu, nw = d->n * nz + d->nx;
    if (!isfinite(*f) || !all_finite(grad, nw) || !all_finite(F, d->nx * d->n)) return 1;
    return 0;
}

/* Constraint residual c (x_0 - p_x0, then x_{k+1} - F_k), its l1 and max norms. */
static void constraint_norms(const rip_dims* d, const double* w, const double* p, const double* F,
                             double* l1, double* linf) {
    int nx = d->nx, nz = nx + d->nu;
    double s1 = 0, sm = 0;
    for (int i = 0; i < nx; ++i) {
        double c = w[i] - p[d->x0_offset + i];
        s1 += fabs(c);
        if (fabs(c) > sm) sm = fabs(c);
    }
    for (int k = 0; k < d->n; ++k)
        for (int i = 0; i < nx; ++i) {
            double c = w[(k + 1) * nz + i] - F[k * nx + i];
            s1 += fabs(c);
            if (fabs(c) > sm) sm = fabs(c);
        }
    *l1 = s1;
    *linf = sm;
}

/* The scaled optimality error at barrier mu (IPOPT's E_mu); pi_0 is free (x_0 is fixed). */
static double optimality_error(const rip_dims* d, rip_work* m, const double* w, const double* p,
                               const double* grad, const double* F, const double* J, double mu) {
    int nx = d->nx, nu = d->nu, nz = nx + nu, n = d->n, nw = n * nz + nx;
    double dual = 0, sum_mult = 0, compl = 0, sum_z = 0;
    int n_mult = nx * (n + 1), n_z = 0;
    for (int k = 0; k <= n; ++k) {
        int width = k < n ? nz : nx;
        for (int i = 0; i < width; ++i) {
            int wi = k * nz + i;
            if (k == 0 && i < nx) continue; /* x_0: its stationarity defines pi_0 */
            double r = grad[wi] - m->zl[wi] + m->zu[wi];
            if (i < nx) r -= m->pi[k * nx + i];
            if (k < n) { /* + [A_k B_k]' pi_{k+1} */
                const double* col = J + k * nx * nz + i * nx;
                for (int j = 0; j < nx; ++j) r += col[j] * m->pi[(k + 1) * nx + j];
            }
            if (fabs(r) > dual) dual = fabs(r);
        }
    }
    for (int i = 0; i < n_mult; ++i) sum_mult += fabs(m->pi[i]);
    for (int i = nx; i < nw; ++i) {
        if (m->has_l[i]) {
            double c = fabs(m->sl[i] * m->zl[i] - mu);
            if (c > compl) compl = c;
            sum_z += m->zl[i];
            ++n_z;
        }
        if (m->has_u[i]) {
            double c = fabs(m->su[i] * m->zu[i] - mu);
            if (c > compl) compl = c;
            sum_z += m->zu[i];
            ++n_z;
        }
    }
    double l1, linf;
    constraint_norms(d, w, p, F, &l1, &linf);
    double s_d = (sum_mult + sum_z) / (double)(n_mult + n_z > 0 ? n_mult + n_z : 1);
    s_d = (s_d > S_MAX ? s_d : S_MAX) / S_MAX;
    double s_c = n_z > 0 ? sum_z / n_z : 0.0;
    s_c = (s_c > S_MAX ? s_c : S_MAX) / S_MAX;
    double e = dual / s_d;
    if (linf > e) e = linf;
    if (compl / s_c > e) e = compl / s_c;
    return e;
}

/* The Newton step's Riccati recursion with the Hessian shifted by delta. 0 on success. */
static int riccati(const rip_dims* d, rip_work* m, const double* w, const double* p, double delta) {
    int nx = d->nx, nu = d->nu, nz = nx + nu, n = d->n;
    double* P = m->P + n * nx * nx; /* P_N, p_N */
    double* pv = m->p + n * nx;
    const double* HN = m->H + n * nz * nz;
    for (int j = 0; j < nx; ++j) {
        for (int i = 0; i < nx; ++i) P[i + j * nx] = HN[i + j * nx];
        int wi = n * nz + j;
        double sig = delta;
        if (m->has_l[wi]) sig += m->zl[wi] / m->sl[wi];
        if (m->has_u[wi]) sig += m->zu[wi] / m->su[wi];
        P[j + j * nx] += sig;
        pv[j] = m->gb[wi];
    }
    for (int k = n - 1; k >= 0; --k) {
        const double* Pn = m->P + (k + 1) * nx * nx;
        const double* pn = m->p + (k + 1) * nx;
        const double* J = m->J + k * nx * nz;
        const double* H = m->H + k * nz * nz;
        double* M = m->M;
        /* PJ = P_{k+1} J (nx x nz) */
        for (int c = 0; c < nz; ++c)
            for (int i = 0; i < nx; ++i) {
                double s = 0;
                for (int j = 0; j < nx; ++j) s += Pn[i + j * nx] * J[j + c * nx];
                m->PJ[i + c * nx] = s;
            }
        /* M = H + J' P J + diag(Sigma + delta) */
        for (int c = 0; c < nz; ++c)
            for (int r = c; r < nz; ++r) {
                double s = H[r + c * nz];
                for (int j = 0; j < nx; ++j) s += J[j + r * nx] * m->PJ[j + c * nx];
                M[r + c * nz] = s;
                M[c + r * nz] = s;
            }
        for (int i = 0; i < nz; ++i) {
            int wi = k * nz + i;
            double sig = delta;
            if (!(k == 0 && i < nx)) {
                if (m->has_l[wi]) sig += m->zl[wi] / m->sl[wi];
                if (m->has_u[wi]) sig += m->zu[wi] / m->su[wi];
            }
            M[i + i * nz] += sig;
        }
        /* h = P b + p, b = F_k - x_{k+1} (the defect); gz = gb_k + J' h */
        for (int i = 0; i < nx; ++i) {
            double s = pn[i];
            for (int j = 0; j < nx; ++j)
                s += Pn[i + j * nx] * (m->F[k * nx + j] - w[(k + 1) * nz + j]);
            m->h[i] = s;
        }
        for (int c = 0; c < nz; ++c) {
            double s = m->gb[k * nz + c];
            for (int j = 0; j < nx; ++j) s += J[j + c * nx] * m->h[j];
            m->gz[c] = s;
        }
        /* Rb = M_uu (Cholesky), K = -Rb^-1 M_ux, kk = -Rb^-1 g_u */
        double* L = m->L;
        for (int c = 0; c < nu; ++c)
            for (int r = 0; r < nu; ++r) L[r + c * nu] = M[(nx + r) + (nx + c) * nz];
        if (chol(L, nu)) return 1;
        double* K = m->K + k * nu * nx;
        double* kk = m->kk + k * nu;
        for (int c = 0; c < nx; ++c)
            for (int r = 0; r < nu; ++r) K[r + c * nu] = -M[(nx + r) + c * nz];
        chol_solve(L, nu, K, nx);
        for (int r = 0; r < nu; ++r) kk[r] = -m->gz[nx + r];
        chol_solve(L, nu, kk, 1);
        /* P_k = M_xx + M_xu K, p_k = g_x + M_xu kk */
        double* Pk = m->P + k * nx * nx;
        double* pk = m->p + k * nx;
        for (int c = 0; c < nx; ++c)
            for (int r = c; r < nx; ++r) {
                double s = M[r + c * nz];
                for (int j = 0; j < nu; ++j) s += M[r + (nx + j) * nz] * K[j + c * nu];
                Pk[r + c * nx] = s;
                Pk[c + r * nx] = s;
            }
        for (int r = 0; r < nx; ++r) {
            double s = m->gz[r];
            for (int j = 0; j < nu; ++j) s += M[r + (nx + j) * nz] * kk[j];
            pk[r] = s;
        }
    }
    /* forward: dx_0 = p_x0 - x_0, du_k = K dx_k + kk, dx_{k+1} = A dx + B du + b, pi = P dx + p */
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
        const double* K = m->K + k * nu * nx;
        const double* kk = m->kk + k * nu;
        double* du = dx + nx;
        for (int r = 0; r < nu; ++r) {
            double s = kk[r];
            for (int c = 0; c < nx; ++c) s += K[r + c * nu] * dx[c];
            du[r] = s;
        }
        const double* J = m->J + k * nx * nz;
        double* dxn = m->dw + (k + 1) * nz;
        for (int i = 0; i < nx; ++i) {
            double s = m->F[k * nx + i] - w[(k + 1) * nz + i];
            for (int c = 0; c < nz; ++c) s += J[i + c * nx] * dx[c];
            dxn[i] = s;
        }
    }
    return all_finite(m->dw, n * nz + nx) && all_finite(m->pi_new, (n + 1) * nx) ? 0 : 2;
}

/* The merit function at a point with slacks s_l = w - l, s_u = u - w. */
static double merit(const rip_dims* d, const rip_work* m, double f, const double* w,
                    const double* p, const double* F, const double* lbw, const double* ubw,
                    double mu, double nu_pen) {
    int nw = d->n * (d->nx + d->nu) + d->nx;
    double phi = f;
    for (int i = d->nx; i < nw; ++i) {
        if (m->has_l[i]) phi -= mu * log(w[i] - lbw[i]);
        if (m->has_u[i]) phi -= mu * log(ubw[i] - w[i]);
    }
    double l1, linf;
    constraint_norms(d, w, p, F, &l1, &linf);
    return phi + nu_pen * l1;
}

/* out: [f, iterations, status, final mu, regularisation, line-search backtracks]
 * opts: [tol, mu_init, bound_push, max_iter, warm] */
int rip_solve(const int* dims_in, const double* opts, const double* p, const double* lbw,
              const double* ubw, double* w, double* lam_g, double* lam_x, double* g_out,
              double* out) {
    rip_dims d = {dims_in[0], dims_in[1], dims_in[2], dims_in[3], dims_in[4]};
    int nx = d.nx, nu = d.nu, nz = nx + nu, n = d.n, nw = n * nz + nx, ng = nx * (n + 1);
    double tol = opts[0], mu = opts[1], push = opts[2];
    int max_iter = (int)opts[3], warm = opts[4] != 0.0;
    int status = RIP_MAX_ITER, iter = 0, backtracks = 0;
    double delta_last = 0.0, nu_pen = 1.0;

    rip_int sz_arg, sz_res, sz_iw, sz_w;
    rip_eval_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    size_t n_blocks = (size_t)n * nx * nz + (size_t)n * nz * nz + (size_t)nx * nx;
    size_t n_dbl = (size_t)sz_w + 2 * ((size_t)nw + (size_t)nx * n + n_blocks) /* eval x2 */
                   + 3 * (size_t)ng + 2 * (size_t)nw + 4 * (size_t)nw         /* iterates */
                   + (size_t)(n + 1) * nx * nx + (size_t)(n + 1) * nx          /* P, p */
                   + (size_t)n * nu * nx + (size_t)n * nu                      /* K, kk */
                   + (size_t)nz * nz + (size_t)nx * nz + (size_t)nx + (size_t)nz + (size_t)nu * nu +
                   (size_t)nw;
    double* block = (double*)calloc(n_dbl, sizeof(double));
    rip_int* iw = (rip_int*)calloc((size_t)sz_iw + 1, sizeof(rip_int));
    const double** arg = (const double**)calloc((size_t)sz_arg + 1, sizeof(double*));
    double** res = (double**)calloc((size_t)sz_res + 1, sizeof(double*));
    unsigned char* flags = (unsigned char*)calloc(2 * (size_t)nw, 1);
    if (!block || !iw || !arg || !res || !flags) {
        free(block), free(iw), free(arg), free(res), free(flags);
        out[2] = RIP_NO_MEMORY;
        return RIP_NO_MEMORY;
    }
    rip_work m;
    double* q = block;
#define TAKE(ptr, count) ((ptr) = q, q += (count))
    m.arg = arg, m.res = res, m.iw = iw;
    TAKE(m.ew, (size_t)sz_w);
    TAKE(m.grad, nw), TAKE(m.F, nx * n), TAKE(m.J, n * nx * nz), TAKE(m.H, n * nz * nz + nx * nx);
    TAKE(m.grad_t, nw), TAKE(m.F_t, nx * n), TAKE(m.J_t, n * nx * nz),
        TAKE(m.H_t, n * nz * nz + nx * nx);
    TAKE(m.pi, ng), TAKE(m.pi_t, ng), TAKE(m.pi_new, ng);
    TAKE(m.zl, nw), TAKE(m.zu, nw), TAKE(m.dw, nw), TAKE(m.w_t, nw), TAKE(m.sl, nw),
        TAKE(m.su, nw);
    TAKE(m.P, (n + 1) * nx * nx), TAKE(m.p, (n + 1) * nx), TAKE(m.K, n * nu * nx),
        TAKE(m.kk, n * nu);
    TAKE(m.M, nz * nz), TAKE(m.PJ, nx * nz), TAKE(m.h, nx), TAKE(m.gz, nz), TAKE(m.L, nu * nu);
    TAKE(m.gb, nw);
#undef TAKE
    m.has_l = flags, m.has_u = flags + nw;

    /* the start: x_0 fixed, the rest pushed inside its bounds */
    for (int i = 0; i < nx; ++i) w[i] = p[d.x0_offset + i];
    for (int i = nx; i < nw; ++i) {
        double l = lbw[i], u = ubw[i];
        m.has_l[i] = l > -BIG_BOUND, m.has_u[i] = u < BIG_BOUND;
        double pl = push * (fabs(l) > 1.0 ? fabs(l) : 1.0);
        double pu = push * (fabs(u) > 1.0 ? fabs(u) : 1.0);
        if (m.has_l[i] && m.has_u[i]) {
            double half = 0.5 * push * (u - l);
            if (pl > half) pl = half;
            if (pu > half) pu = half;
        }
        if (m.has_l[i] && w[i] < l + pl) w[i] = l + pl;
        if (m.has_u[i] && w[i] > u - pu) w[i] = u - pu;
        if (m.has_l[i]) m.sl[i] = w[i] - l;
        if (m.has_u[i]) m.su[i] = u - w[i];
    }
    for (int i = 0; i < ng; ++i) m.pi[i] = warm ? -lam_g[i] : 0.0;
    for (int i = 0; i < nw; ++i) {
        double lx = warm ? lam_x[i] : 0.0;
        m.zl[i] = m.has_l[i] ? (warm ? fmax(-lx, mu / m.sl[i]) : 1.0) : 0.0;
        m.zu[i] = m.has_u[i] ? (warm ? fmax(lx, mu / m.su[i]) : 1.0) : 0.0;
        if (i < nx) m.zl[i] = m.zu[i] = 0.0;
    }

    if (evaluate(&m, &d, w, p, m.pi, &m.f, m.grad, m.F, m.J, m.H)) {
        status = RIP_EVAL_FAILED;
        goto done;
    }
    for (iter = 0;; ++iter) {
        if (optimality_error(&d, &m, w, p, m.grad, m.F, m.J, 0.0) <= tol) {
            status = RIP_SUCCESS;
            break;
        }
        if (iter >= max_iter) {
            status = RIP_MAX_ITER;
            break;
        }
        while (mu > tol / 10.0 && optimality_error(&d, &m, w, p, m.grad, m.F, m.J, mu) <= KAPPA_EPS * mu) {
            double next = fmin(KAPPA_MU * mu, pow(mu, THETA_MU));
            mu = fmax(tol / 10.0, next);
        }
        /* the barrier gradient */
        for (int i = 0; i < nw; ++i) {
            double g = m.grad[i];
            if (i >= nx) {
                if (m.has_l[i]) g -= mu / m.sl[i];
                if (m.has_u[i]) g += mu / m.su[i];
            }
            m.gb[i] = g;
        }
        /* the Newton step, with IPOPT's inertia correction */
        double delta = 0.0;
        int rc = riccati(&d, &m, w, p, 0.0);
        if (rc == 1) {
            delta = delta_last > 0.0 ? fmax(1e-20, delta_last / 3.0) : 1e-4;
            while ((rc = riccati(&d, &m, w, p, delta)) == 1) {
                delta *= delta_last > 0.0 ? 8.0 : 100.0;
                if (delta > 1e20) break;
            }
            delta_last = delta;
        }
        if (rc != 0) {
            status = rc == 1 ? RIP_REGULARISATION_FAILED : RIP_NOT_FINITE;
            break;
        }
        if (delta > out[4]) out[4] = delta;
        /* fraction to the boundary, primal and dual */
        double tau = fmax(0.99, 1.0 - mu);
        double a_pr = 1.0, a_du = 1.0;
        for (int i = nx; i < nw; ++i) {
            double dwi = m.dw[i];
            if (m.has_l[i]) {
                if (dwi < 0 && -tau * m.sl[i] / dwi < a_pr) a_pr = -tau * m.sl[i] / dwi;
                double dz = mu / m.sl[i] - m.zl[i] - m.zl[i] / m.sl[i] * dwi;
                if (dz < 0 && -tau * m.zl[i] / dz < a_du) a_du = -tau * m.zl[i] / dz;
            }
            if (m.has_u[i]) {
                if (dwi > 0 && tau * m.su[i] / dwi < a_pr) a_pr = tau * m.su[i] / dwi;
                double dz = mu / m.su[i] - m.zu[i] + m.zu[i] / m.su[i] * dwi;
                if (dz < 0 && -tau * m.zu[i] / dz < a_du) a_du = -tau * m.zu[i] / dz;
            }
        }
        /* backtracking on the l1 merit function of the barrier problem */
        double pi_max = 0.0;
        for (int i = 0; i < ng; ++i) pi_max = fmax(pi_max, fabs(m.pi_new[i]));
        if (nu_pen < 1.1 * pi_max) nu_pen = fmax(1.5 * pi_max, 2.0 * nu_pen);
        double l1, linf;
        constraint_norms(&d, w, p, m.F, &l1, &linf);
        double slope = -nu_pen * l1;
        for (int i = 0; i < nw; ++i) slope += m.gb[i] * m.dw[i];
        double phi0 = merit(&d, &m, m.f, w, p, m.F, lbw, ubw, mu, nu_pen);
        double alpha = a_pr;
        int accepted = 0;
        for (int ls = 0; ls < 30; ++ls) {
            for (int i = 0; i < nw; ++i) m.w_t[i] = w[i] + alpha * m.dw[i];
            for (int i = 0; i < ng; ++i) m.pi_t[i] = m.pi[i] + alpha * (m.pi_new[i] - m.pi[i]);
            if (evaluate(&m, &d, m.w_t, p, m.pi_t, &m.f_t, m.grad_t, m.F_t, m.J_t, m.H_t) == 0) {
                double phi = merit(&d, &m, m.f_t, m.w_t, p, m.F_t, lbw, ubw, mu, nu_pen);
                if (isfinite(phi) &&
                    (phi <= phi0 + ETA_ARMIJO * alpha * (slope < 0 ? slope : 0) ||
                     fabs(phi - phi0) <= 1e-12 * fmax(1.0, fabs(phi0)))) {
                    accepted = 1;
                    break;
                }
            }
            alpha *= 0.5;
            ++backtracks;
        }
        if (!accepted) {
            status = RIP_LINE_SEARCH_FAILED;
            break;
        }
        /* accept: the trial point and its evaluation become the current ones */
        double* tmp;
        for (int i = 0; i < nw; ++i) {
            double dwi = m.dw[i];
            if (m.has_l[i] && i >= nx) {
                double dz = mu / m.sl[i] - m.zl[i] - m.zl[i] / m.sl[i] * dwi;
                m.zl[i] += a_du * dz;
            }
            if (m.has_u[i] && i >= nx) {
                double dz = mu / m.su[i] - m.zu[i] + m.zu[i] / m.su[i] * dwi;
                m.zu[i] += a_du * dz;
            }
            w[i] = m.w_t[i];
            if (m.has_l[i]) m.sl[i] = w[i] - lbw[i];
            if (m.has_u[i]) m.su[i] = ubw[i] - w[i];
            /* IPOPT's safeguard: z s within a factor kappa_sigma of mu */
            if (m.has_l[i] && i >= nx)
                m.zl[i] = fmax(fmin(m.zl[i], KAPPA_SIGMA * mu / m.sl[i]), mu / (KAPPA_SIGMA * m.sl[i]));
            if (m.has_u[i] && i >= nx)
                m.zu[i] = fmax(fmin(m.zu[i], KAPPA_SIGMA * mu / m.su[i]), mu / (KAPPA_SIGMA * m.su[i]));
        }
        tmp = m.pi, m.pi = m.pi_t, m.pi_t = tmp;
        m.f = m.f_t;
        tmp = m.grad, m.grad = m.grad_t, m.grad_t = tmp;
        tmp = m.F, m.F = m.F_t, m.F_t = tmp;
        tmp = m.J, m.J = m.J_t, m.J_t = tmp;
        tmp = m.H, m.H = m.H_t, m.H_t = tmp;
    }

done:
    /* pi_0 from x_0's stationarity: pi_0 = grad_x0 + A_0' pi_1 */
    if (status != RIP_EVAL_FAILED) {
        for (int i = 0; i < nx; ++i) {
            double s = m.grad[i];
            const double* col = m.J + i * nx;
            for (int j = 0; j < nx; ++j) s += col[j] * m.pi[nx + j];
            m.pi[i] = s;
        }
        for (int i = 0; i < ng; ++i) lam_g[i] = -m.pi[i];
        for (int i = 0; i < nw; ++i) lam_x[i] = m.zu[i] - m.zl[i];
        for (int i = 0; i < nx; ++i) g_out[i] = w[i] - p[d.x0_offset + i];
        for (int k = 0; k < n; ++k)
            for (int i = 0; i < nx; ++i) g_out[(k + 1) * nx + i] = w[(k + 1) * nz + i] - m.F[k * nx + i];
        out[0] = m.f;
    } else {
        out[0] = NAN;
    }
    out[1] = iter;
    out[2] = status;
    out[3] = mu;
    out[5] = backtracks;
    free(block), free(iw), free(arg), free(res), free(flags);
    return status;
}
