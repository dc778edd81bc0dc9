/*
 * sim_driver.c -- fixed-step closed-loop time loop, run entirely in C.
 *
 * This is the hand-written half of a compiled simulator built by codegen/simulator.py.
 * It is not compiled on its own: the Python side writes the driver's translation unit made of
 *
 *   1. a configuration block (#define RLED_SIM_NX ... , which functions exist),
 *   2. the prototypes of the problem's CasADi functions, renamed rled_sim_f_<role>, each
 *      generated into a translation unit of its own (compiled in parallel, linked with this one),
 *   3. this file,
 *
 * and compiles them with -std=c99 -Wall -Wextra -Werror -pedantic.
 *
 * Schemes (see the Python module docstring for the reasoning):
 * Every function also takes the run-time parameters p[RLED_SIM_NP] (possibly none) as its fourth
 * input: the numbers of the run (gains, motors, inertias, imperfection levels), passed by the
 * caller in par and the same for every call.
 *   continuous: s = hold(t, x, dt) and lam = linear(t, x, dt) (if given) once per step, then one step of exponential RK4
 *               (classical RK4 when the decay rates are zero) on dx = rhs(t, x, s) with s
 *               frozen over the four stages.
 *   sampled:    every sample_every steps (u, dxc) = controller(t, xp, xc), u held,
 *               xc <- xc + Ts*dxc (explicit Euler over Ts = sample_every*dt); between
 *               samples the same step on dxp = plant(t, xp, u) with step dt.
 *   adaptive:   (continuous mode, tol[0] > 0) every step dt is covered by substeps of the
 *               Rosenbrock-W method ROS34PW2 with its embedded error estimate, the substep
 *               chosen by accuracy (rtol = tol[0], atol = tol[1]) and carried across steps and
 *               calls in adapt[0]; the W matrix is exact on the stiff rows (stiff(t, x), the
 *               currents' Jacobian rows) and -diag(lam) elsewhere. With RLED_SIM_RODAS the
 *               method is Rodas5P instead (order 5, stiff(t, x) the whole Jacobian and df/dt, taken
 *               at every substep's start; the grid by its dense output). No hold: smooth laws only.
 * After every step the new state is checked: any NaN/Inf or |x_i| > bound_i stops the run
 * with RLED_SIM_DIVERGED, x keeps the last good state and x_fail receives the bad one.
 * Optional entries of p (codegen.sim_problem.DriverRows, -1 when absent): RLED_SIM_NOISE_N entries
 * from RLED_SIM_NOISE_ROW receive standard normal draws (continuous: draw k / every at step k;
 * sampled: draw k / sample_every at each sample instant), and in the sampled mode a non-zero
 * entry RLED_SIM_DELAY_ROW applies each command one sample later (u[NU..2NU) holds it meanwhile).
 *
 * Memory: no allocation here. The caller passes the state, the log arrays (already sized
 * for the rows this call may write) and one work array of rled_sim_info()[RLED_SIM_INFO_SZ_W]
 * reals and one of [RLED_SIM_INFO_SZ_IW] integers. No static mutable data: calls on distinct
 * buffers may run concurrently.
 */

#include <math.h>
#include <string.h>

#define RLED_SIM_ABI_VERSION 5

/* Lengths of rled_sim_run's run options tol (rtol, atol, largest and first substep, norm,
 * controller, dense output, a spare zero) and of the adaptive scheme's state adapt carried across
 * calls (its slots: see rled_sim_advance; all zero at a run's start but [3] = -1). Callers size
 * their arrays from these two lines: codegen.simulator reads them from this file and writes them
 * into every unit that calls the driver (codegen.fmi); tests/test_schemes.py checks that the
 * driver indexes neither array beyond them. */
#define RLED_SIM_TOL_LEN 8
#define RLED_SIM_ADAPT_LEN 10

/* Status codes returned by rled_sim_run. */
#define RLED_SIM_OK 0
#define RLED_SIM_DIVERGED 1
#define RLED_SIM_EVAL_FAILED 2
#define RLED_SIM_BAD_CALL 3
#define RLED_SIM_STEP_FAILED 4

/* Modes. */
#define RLED_SIM_CONTINUOUS 0
#define RLED_SIM_SAMPLED 1

/* Function ids reported in info[1] when a CasADi function returns non-zero. */
#define RLED_SIM_FN_NONE 0
#define RLED_SIM_FN_RHS 1
#define RLED_SIM_FN_HOLD 2
#define RLED_SIM_FN_PLANT 3
#define RLED_SIM_FN_CONTROLLER 4
#define RLED_SIM_FN_OUTPUTS 5
#define RLED_SIM_FN_LINEAR 6
#define RLED_SIM_FN_STIFF 7

/* Layout of the array written by rled_sim_info. */
#define RLED_SIM_INFO_ABI 0
#define RLED_SIM_INFO_NX 1
#define RLED_SIM_INFO_NS 2
#define RLED_SIM_INFO_NXP 3
#define RLED_SIM_INFO_NXC 4
#define RLED_SIM_INFO_NU 5
#define RLED_SIM_INFO_NY 6
#define RLED_SIM_INFO_SZ_W 7
#define RLED_SIM_INFO_SZ_IW 8
#define RLED_SIM_INFO_INT_SIZE 9
#define RLED_SIM_INFO_REAL_SIZE 10
#define RLED_SIM_INFO_MODES 11
#define RLED_SIM_INFO_NP 12
#define RLED_SIM_INFO_LEN 13

/* Scratch reals used by the loop, placed in front of the CasADi work vector. */
#define RLED_SIM_SCRATCH                                                                                    \
  (24 * RLED_SIM_NX + RLED_SIM_NS + RLED_SIM_NXC + RLED_SIM_STIFF_N * (RLED_SIM_NX + RLED_SIM_STIFF_N + 1) + \
   (RLED_SIM_ROD_STAGES + 1) * RLED_SIM_NX)
/* Scratch integers: the stiff block's LU (its pivot order, then the nonzero columns of each row
 * of L, of U and of the Jacobian rows, each list after its count), placed in front of CasADi's. */
#define RLED_SIM_ISCRATCH \
  (RLED_SIM_STIFF_N * (6 + 2 * RLED_SIM_STIFF_N + 2 * RLED_SIM_NX) + 1 + RLED_SIM_OPS_MAX)
/* The recorded elimination of the stiff block's LU (rled_sim_factor): per eliminated entry its
 * place, the pivot's, the number of updates and their (target, source) places. */
#define RLED_SIM_OPS_MAX \
  (3 * RLED_SIM_STIFF_N * RLED_SIM_STIFF_N + RLED_SIM_STIFF_N * RLED_SIM_STIFF_N * RLED_SIM_STIFF_N)

typedef int (*rled_sim_fn)(const casadi_real **arg, casadi_real **res, casadi_int *iw,
                           casadi_real *w, int mem);

/* RLED_SIM_SZ_ARG >= 4 and RLED_SIM_SZ_RES >= 2 are guaranteed by the configuration. */
typedef struct {
  const casadi_real *arg[RLED_SIM_SZ_ARG];
  casadi_real *res[RLED_SIM_SZ_RES];
  casadi_real *par; /* the run-time parameters p: every call's fourth input */
  casadi_int *iw;
  casadi_real *w;
  casadi_real *k1, *k2, *k3, *k4, *xa, *xt, *xn, *lam, *coef, *s, *dxc;
  casadi_real *ay, *af, *ag, *atry, *aerr, *jac, *lu; /* the adaptive scheme's */
  casadi_real *ax, *afx, *px, *pfx; /* its own state and slope, and the previous ones (dense output) */
  casadi_real *dinv;                 /* 1 / (1 + h gamma lam) on the rows outside the stiff block */
  casadi_real *stage, *ft;           /* Rodas5P's stages (RLED_SIM_ROD_STAGES x NX) and df/dt */
  casadi_int *piv, *lnz, *unz, *jnz; /* the LU's order; rows' nonzero columns: m counts, then m lists */
  casadi_int *inv, *ops;              /* the order's inverse; the recorded elimination (ops[0]: length) */
  casadi_int *jnz_rec;                /* the Jacobian rows' nonzeros when the elimination was recorded */
  int mem_rhs, mem_hold, mem_plant, mem_controller, mem_outputs, mem_linear, mem_stiff;
} rled_sim_work;

/* Evaluate f(a0, a1, a2, p) -> (r0, r1) with memory slot mem; f ignores arguments it lacks. */
static int rled_sim_call(rled_sim_fn f, int mem, rled_sim_work *ws, const casadi_real *a0,
                         const casadi_real *a1, const casadi_real *a2, casadi_real *r0,
                         casadi_real *r1) {
  ws->arg[0] = a0;
  ws->arg[1] = a1;
  ws->arg[2] = a2;
  ws->arg[3] = ws->par;
  ws->res[0] = r0;
  ws->res[1] = r1;
  return f(ws->arg, ws->res, ws->iw, ws->w, mem);
}

#if RLED_SIM_HAS_LINEAR || RLED_SIM_SPLIT >= 0
/* phi_k(z) = sum_j z^j/(j+k)!, k = 1..3, as codegen/schemes.py computes it: the series below
 * |z| = 1, the recursion phi_k = (phi_{k-1} - 1/(k-1)!)/z above. */
static casadi_real rled_sim_phi(int k, casadi_real z) {
  casadi_real term, total, value, fact;
  int j;
  if (fabs(z) < 1.0) {
    fact = 1.0;
    for (j = 2; j <= k; ++j) fact *= (casadi_real)j;
    term = 1.0 / fact;
    total = 0.0;
    for (j = 0; j < 30; ++j) {
      total += term;
      term *= z / (casadi_real)(j + k + 1);
    }
    return total;
  }
  value = exp(z);
  fact = 1.0;
  for (j = 1; j <= k; ++j) {
    value = (value - 1.0 / fact) / z;
    fact *= (casadi_real)j;
  }
  return value;
}

/* The scheme's coefficients (rows E, E2, A, F1, F2, F3) for rates lam and step dt. */
static void rled_sim_coefficients(const casadi_real *lam, casadi_real dt, casadi_real *coef) {
  casadi_int j;
  casadi_real z, p1, p2, p3;
  for (j = 0; j < RLED_SIM_NX; ++j) {
    if (lam[j] == 0.0) {
      coef[j] = 1.0;
      coef[RLED_SIM_NX + j] = 1.0;
      coef[2 * RLED_SIM_NX + j] = 0.5 * dt;
      coef[3 * RLED_SIM_NX + j] = dt / 6.0;
      coef[4 * RLED_SIM_NX + j] = dt / 3.0;
      coef[5 * RLED_SIM_NX + j] = dt / 6.0;
      continue;
    }
    z = -lam[j] * dt;
    p1 = rled_sim_phi(1, z);
    p2 = rled_sim_phi(2, z);
    p3 = rled_sim_phi(3, z);
    coef[j] = exp(z);
    coef[RLED_SIM_NX + j] = exp(0.5 * z);
    coef[2 * RLED_SIM_NX + j] = 0.5 * dt * rled_sim_phi(1, 0.5 * z);
    coef[3 * RLED_SIM_NX + j] = dt * (p1 - 3.0 * p2 + 4.0 * p3);
    coef[4 * RLED_SIM_NX + j] = 2.0 * dt * (p2 - 2.0 * p3);
    coef[5 * RLED_SIM_NX + j] = dt * (4.0 * p3 - p2);
  }
}
#endif

/* One step of the exponential RK4 scheme (ETDRK4, codegen/schemes.py) of dx = f(t, x, p) of
 * size n with p held; result in xn (not aliasing x). coef holds the rows E, E2, A, F1, F2, F3
 * (each RLED_SIM_NX long, the first n entries used) and decay the rates lambda of the linear
 * part; with lambda = 0 the coefficients are RK4's and this is the classical RK4 step. */
static int rled_sim_step(rled_sim_fn f, int mem, rled_sim_work *ws, casadi_int n, casadi_real t,
                         casadi_real dt, const casadi_real *x, const casadi_real *p,
                         const casadi_real *coef, const casadi_real *decay, casadi_real *xn) {
  casadi_int j;
  const casadi_real *E = coef, *E2 = coef + RLED_SIM_NX, *A = coef + 2 * RLED_SIM_NX;
  const casadi_real *F1 = coef + 3 * RLED_SIM_NX, *F2 = coef + 4 * RLED_SIM_NX;
  const casadi_real *F3 = coef + 5 * RLED_SIM_NX;
  casadi_real half = 0.5 * dt;
  casadi_real tm = t + half, te = t + dt;
  if (rled_sim_call(f, mem, ws, &t, x, p, ws->k1, 0)) return 1;
  for (j = 0; j < n; ++j) {
    ws->k1[j] += decay[j] * x[j];
    ws->xa[j] = E2[j] * x[j] + A[j] * ws->k1[j];
  }
  if (rled_sim_call(f, mem, ws, &tm, ws->xa, p, ws->k2, 0)) return 1;
  for (j = 0; j < n; ++j) {
    ws->k2[j] += decay[j] * ws->xa[j];
    ws->xt[j] = E2[j] * x[j] + A[j] * ws->k2[j];
  }
  if (rled_sim_call(f, mem, ws, &tm, ws->xt, p, ws->k3, 0)) return 1;
  for (j = 0; j < n; ++j) {
    ws->k3[j] += decay[j] * ws->xt[j];
    ws->xt[j] = E2[j] * ws->xa[j] + A[j] * (2.0 * ws->k3[j] - ws->k1[j]);
  }
  if (rled_sim_call(f, mem, ws, &te, ws->xt, p, ws->k4, 0)) return 1;
  for (j = 0; j < n; ++j) {
    ws->k4[j] += decay[j] * ws->xt[j];
    xn[j] = E[j] * x[j] + F1[j] * ws->k1[j] + F2[j] * (ws->k2[j] + ws->k3[j]) + F3[j] * ws->k4[j];
  }
  return 0;
}

#if RLED_SIM_HAS_CONTINUOUS
/* The adaptive scheme: ROS34PW2 of Rang and Angermann (BIT Numer. Math. 45, 2005), a
 * four-stage Rosenbrock-W method of order 3 with an embedded solution of order 2, stiffly
 * accurate and L-stable. A W-method keeps its order for any matrix T in place of the Jacobian,
 * so T is taken where the stiffness is: the exact Jacobian rows of the stiff block (the
 * currents, whose boundary layer couples them to every state through I~ = I - I_d) and
 * -diag(lam) on the other rows; the time derivative of f is not needed (its column of T is 0).
 * Stage i (c_i = sum_j a_ij; the table rled_ros_* is written into the configuration block from
 * codegen.schemes.ROS34PW2, which also steps the NumPy reference the tests compare with):
 *   (1 - h gamma T) K_i = h f(t + c_i h, x + sum_j a_ij K_j) + h T sum_j g_ij K_j,  j < i
 *   x+ = x + sum_i b_i K_i,  error estimate sum_i e_i K_i  (e = b - b_embedded). */
#if !RLED_SIM_RODAS
typedef char rled_ros_stages_fit[RLED_ROS_STAGES <= 4 ? 1 : -1]; /* the stages live in k1..k4 */
#endif

/* 1 if row j lies in the stiff block. */
static int rled_sim_in_block(casadi_int j) {
  return j >= RLED_SIM_STIFF_ROW && j < RLED_SIM_STIFF_ROW + RLED_SIM_STIFF_N;
}

#if !RLED_SIM_RODAS
/* out = T g: the stiff block's Jacobian rows (their nonzeros, ws->jnz), -lam elsewhere. */
static void rled_sim_apply_t(const rled_sim_work *ws, const casadi_real *g, casadi_real *out) {
  casadi_int j, c;
  const casadi_int *list;
  for (j = 0; j < RLED_SIM_NX; ++j) out[j] = -ws->lam[j] * g[j];
  for (j = 0; j < RLED_SIM_STIFF_N; ++j) {
    casadi_real acc = 0.0;
    list = ws->jnz + RLED_SIM_STIFF_N + j * RLED_SIM_NX;
    for (c = 0; c < ws->jnz[j]; ++c) acc += ws->jac[j * RLED_SIM_NX + list[c]] * g[list[c]];
    out[RLED_SIM_STIFF_ROW + j] = acc;
  }
}
#endif

/* The nonzero columns of each of the m rows of a (row stride ld, columns from..to-1 of row j
 * with from = lo ? 0 : j + 1, to = lo ? j : cols) into nz: m counts, then the lists (stride ld). */
static void rled_sim_nonzeros(const casadi_real *a, casadi_int m, casadi_int ld, casadi_int cols, int part,
                              casadi_int *nz) {
  casadi_int j, c, from, to;
  for (j = 0; j < m; ++j) {
    from = part == 1 ? j + 1 : 0;
    to = part == -1 ? j : cols;
    nz[j] = 0;
    for (c = from; c < to; ++c) {
      if (a[j * ld + c] != 0.0) nz[m + j * ld + nz[j]++] = c;
    }
  }
}

/* LU of the stiff block of W = 1 - hg*T into ws->lu, its rows and columns taken in the order of
 * the smallest remaining diagonal of at least RLED_SIM_PIVOT_MIN (a symmetric permutation,
 * ws->piv): the non-stiff rows, near the identity, first and the stiff ones (the currents, whose
 * diagonal 1 + hg R/L is large) last, on their Schur complement, so that a full T fills in only
 * a few columns; only the nonzeros are eliminated (ws->lnz, ws->unz). 1 if singular. */
#define RLED_SIM_PIVOT_MIN 0.25
static int rled_sim_factor(rled_sim_work *ws, casadi_real hg, casadi_real *pattern) {
  casadi_int r, c, k, p, q, i, n, m = RLED_SIM_STIFF_N, *row = ws->unz + m; /* row k's nonzeros */
  casadi_int *op = ws->ops + 1, *list;
  casadi_real *a = ws->lu, big, tmp, l;
  if (*pattern > 0.0) { /* the order and the elimination recorded with this T: replay them */
    memset(a, 0, sizeof(casadi_real) * (size_t)(m * m));
    for (r = 0; r < m; ++r) {
      a[r * m + r] = 1.0;
      list = ws->jnz + m + (ws->piv[r]) * RLED_SIM_NX;
      for (c = 0; c < ws->jnz[ws->piv[r]]; ++c) {
        if (rled_sim_in_block(list[c])) {
          a[r * m + ws->inv[list[c] - RLED_SIM_STIFF_ROW]] -= hg * ws->jac[ws->piv[r] * RLED_SIM_NX + list[c]];
        }
      }
    }
    for (i = 0; i < ws->ops[0];) {
      if (!(fabs(a[op[i + 1]]) > 0.0)) return 1;
      l = a[op[i]] /= a[op[i + 1]];
      n = op[i + 2];
      i += 3;
      for (c = 0; c < n; ++c, i += 2) a[op[i]] -= l * a[op[i + 1]];
    }
    for (k = 0; k < m; ++k) {
      if (!(fabs(a[k * m + k]) > 0.0) || !isfinite(a[k * m + k])) return 1;
    }
    return 0;
  }
  for (r = 0; r < m; ++r) {
    for (c = 0; c < m; ++c) a[r * m + c] = -hg * ws->jac[r * RLED_SIM_NX + RLED_SIM_STIFF_ROW + c];
    a[r * m + r] += 1.0;
    ws->piv[r] = r;
  }
  i = 0;
  for (k = 0; k < m; ++k) {
    p = -1; /* the smallest diagonal of at least RLED_SIM_PIVOT_MIN, else the largest */
    for (r = k; r < m; ++r) {
      tmp = fabs(a[r * m + r]);
      if (tmp >= RLED_SIM_PIVOT_MIN && (p < 0 || tmp < fabs(a[p * m + p]))) p = r;
    }
    if (p < 0) {
      p = k;
      for (r = k + 1; r < m; ++r) {
        if (fabs(a[r * m + r]) > fabs(a[p * m + p])) p = r;
      }
    }
    big = fabs(a[p * m + p]);
    if (!(big > 0.0) || !isfinite(big)) return 1;
    if (p != k) { /* swap rows and columns k and p */
      for (c = 0; c < m; ++c) {
        tmp = a[k * m + c];
        a[k * m + c] = a[p * m + c];
        a[p * m + c] = tmp;
      }
      for (r = 0; r < m; ++r) {
        tmp = a[r * m + k];
        a[r * m + k] = a[r * m + p];
        a[r * m + p] = tmp;
      }
      q = ws->piv[k];
      ws->piv[k] = ws->piv[p];
      ws->piv[p] = q;
    }
    q = 0;
    for (c = k + 1; c < m; ++c) {
      if (a[k * m + c] != 0.0) row[q++] = c;
    }
    for (r = k + 1; r < m; ++r) {
      if (a[r * m + k] == 0.0) continue;
      l = a[r * m + k] /= a[k * m + k];
      for (c = 0; c < q; ++c) a[r * m + row[c]] -= l * a[k * m + row[c]];
    }
  }
  /* the order found, the same elimination again in it, without swaps, recorded for the replays */
  for (k = 0; k < m; ++k) ws->inv[ws->piv[k]] = k;
  for (r = 0; r < m; ++r) {
    for (c = 0; c < m; ++c) {
      a[r * m + c] = -hg * ws->jac[ws->piv[r] * RLED_SIM_NX + RLED_SIM_STIFF_ROW + ws->piv[c]];
    }
    a[r * m + r] += 1.0;
  }
  for (k = 0; k < m; ++k) {
    q = 0;
    for (c = k + 1; c < m; ++c) {
      if (a[k * m + c] != 0.0) row[q++] = c;
    }
    for (r = k + 1; r < m; ++r) {
      if (a[r * m + k] == 0.0) continue;
      l = a[r * m + k] /= a[k * m + k];
      op[i++] = r * m + k;
      op[i++] = k * m + k;
      op[i++] = q;
      for (c = 0; c < q; ++c) {
        a[r * m + row[c]] -= l * a[k * m + row[c]];
        op[i++] = r * m + row[c];
        op[i++] = k * m + row[c];
      }
    }
    if (!(fabs(a[k * m + k]) > 0.0) || !isfinite(a[k * m + k])) return 1;
  }
  ws->ops[0] = i;
  memcpy(ws->jnz_rec, ws->jnz, sizeof(casadi_int) * (size_t)(m * (1 + RLED_SIM_NX)));
  rled_sim_nonzeros(a, m, m, m, -1, ws->lnz);
  rled_sim_nonzeros(a, m, m, m, 1, ws->unz);
  *pattern = 1.0;
  return 0;
}

/* K = W^{-1} r for W = 1 - hg*T: rows outside the block are diagonal, then the block's rows
 * (coupled to the others through the Jacobian rows) by the LU of rled_sim_factor. */
static void rled_sim_solve_w(rled_sim_work *ws, casadi_real hg, const casadi_real *r, casadi_real *k) {
  casadi_int j, c, m = RLED_SIM_STIFF_N;
  casadi_real tmp, *y = ws->lu + m * m; /* the block's right-hand side, after the LU */
  (void)hg; /* the diagonal rows' 1 / (1 + hg lam), ws->dinv, are set with the LU */
  for (j = 0; j < RLED_SIM_NX; ++j) k[j] = r[j] * ws->dinv[j];
  if (m == 0) return;
  for (j = 0; j < m; ++j) {
    casadi_int row = ws->piv[j], *list = ws->jnz + m + row * RLED_SIM_NX;
    tmp = r[RLED_SIM_STIFF_ROW + row];
    for (c = 0; RLED_SIM_STIFF_N < RLED_SIM_NX && c < ws->jnz[row]; ++c) { /* none when the block is every row */
      if (!rled_sim_in_block(list[c])) tmp += hg * ws->jac[row * RLED_SIM_NX + list[c]] * k[list[c]];
    }
    y[j] = tmp; /* in the LU's order */
  }
  for (j = 0; j < m; ++j) { /* forward substitution, the nonzeros of L */
    const casadi_int *list = ws->lnz + m + j * m;
    for (c = 0; c < ws->lnz[j]; ++c) y[j] -= ws->lu[j * m + list[c]] * y[list[c]];
  }
  for (j = m - 1; j >= 0; --j) { /* back substitution, the nonzeros of U */
    const casadi_int *list = ws->unz + m + j * m;
    for (c = 0; c < ws->unz[j]; ++c) y[j] -= ws->lu[j * m + list[c]] * y[list[c]];
    y[j] /= ws->lu[j * m + j];
  }
  for (j = 0; j < m; ++j) k[RLED_SIM_STIFF_ROW + ws->piv[j]] = y[j];
}

/* T at (t, x): lam (decay, or linear(t, x, h)) and the stiff block's Jacobian rows. */
static int rled_sim_t_matrix(rled_sim_work *ws, casadi_real t, const casadi_real *x, casadi_real h,
                             const casadi_real *decay, casadi_int *info, int *same) {
  *same = 0;
  (void)t; /* used only by the functions that exist */
  (void)x;
#if RLED_SIM_HAS_LINEAR
  (void)decay;
  if (rled_sim_call(rled_sim_f_linear, ws->mem_linear, ws, &t, x, &h, ws->lam, 0)) {
    info[1] = RLED_SIM_FN_LINEAR;
    return RLED_SIM_EVAL_FAILED;
  }
#else
  (void)h;
  memcpy(ws->lam, decay, sizeof(casadi_real) * RLED_SIM_NX);
#endif
#if RLED_SIM_HAS_STIFF
  {
    casadi_int j;
    if (rled_sim_call(rled_sim_f_stiff, ws->mem_stiff, ws, &t, x, 0, ws->jac, RLED_SIM_RODAS ? ws->ft : 0)) {
      info[1] = RLED_SIM_FN_STIFF;
      return RLED_SIM_EVAL_FAILED;
    }
    for (j = 0; j < RLED_SIM_STIFF_N; ++j) ws->lam[RLED_SIM_STIFF_ROW + j] = 0.0; /* T's block is jac */
    /* A derivative that does not exist where it is taken (a norm's kink at zero, 0/0) is NaN; any
     * T keeps the method's order, so such an entry is left out of T instead of poisoning W. */
    for (j = 0; j < RLED_SIM_STIFF_N * RLED_SIM_NX; ++j) {
      if (!isfinite(ws->jac[j])) ws->jac[j] = 0.0;
    }
#if RLED_SIM_RODAS
    for (j = 0; j < RLED_SIM_NX; ++j) {
      if (!isfinite(ws->ft[j])) ws->ft[j] = 0.0;
    }
#endif
    rled_sim_nonzeros(ws->jac, RLED_SIM_STIFF_N, RLED_SIM_NX, RLED_SIM_NX, 0, ws->jnz);
    /* the same nonzeros as when the LU's order and elimination were recorded: they serve this T too */
    *same = 1;
    for (j = 0; j < RLED_SIM_STIFF_N && *same; ++j) {
      casadi_int c, at = RLED_SIM_STIFF_N + j * RLED_SIM_NX;
      if (ws->jnz[j] != ws->jnz_rec[j]) *same = 0;
      for (c = 0; c < ws->jnz[j] && *same; ++c) *same = ws->jnz[at + c] == ws->jnz_rec[at + c];
    }
  }
#else
  (void)info;
#endif
  {
    casadi_int j;
    for (j = 0; j < RLED_SIM_NX; ++j) {
      if (!isfinite(ws->lam[j]) || ws->lam[j] < 0.0) ws->lam[j] = 0.0;
    }
  }
  return RLED_SIM_OK;
}

/* Stage i of a Rosenbrock step from (t, x): its argument ws->ay = x + sum_l a_row[l] stage[l] and
 * ws->ag = sum_l g_row[l] stage[l] over the stages before it, then ws->af = f(ts, ws->ay). The first
 * stage's slope f(t, x) does not depend on h: it is ws->afx when *fx_valid (a rejected attempt's,
 * or the dense output's), else evaluated here and kept there. Returns 1 if rhs failed. */
static int rled_sim_stage_slope(rled_sim_work *ws, casadi_int i, casadi_real *const *stage, const casadi_real *a_row,
                                const casadi_real *g_row, casadi_real ts, const casadi_real *x,
                                casadi_real *fx_valid) {
  casadi_int j, l;
  for (j = 0; j < RLED_SIM_NX; ++j) {
    casadi_real y = x[j], g = 0.0;
    for (l = 0; l < i; ++l) {
      y += a_row[l] * stage[l][j];
      g += g_row[l] * stage[l][j];
    }
    ws->ay[j] = y;
    ws->ag[j] = g;
  }
  if (i == 0) {
    if (!(*fx_valid > 0.0)) {
      if (rled_sim_call(rled_sim_f_rhs, ws->mem_rhs, ws, &ts, ws->ay, ws->s, ws->afx, 0)) return 1;
      *fx_valid = 1.0;
    }
    memcpy(ws->af, ws->afx, sizeof(casadi_real) * RLED_SIM_NX);
    return 0;
  }
  return rled_sim_call(rled_sim_f_rhs, ws->mem_rhs, ws, &ts, ws->ay, ws->s, ws->af, 0) != 0;
}

#if RLED_SIM_RODAS
/* One attempt of Rodas5P (codegen.schemes.RODAS5P, the transformed form of Hairer and Wanner II,
 * IV.7) from (t, x) over h with J = T (the whole Jacobian) and f_t = ws->ft taken at (t, x):
 *   (1 - h gamma J) U_i = h gamma (f(t + c_i h, x + sum_j a_ij U_j) + sum_j (C_ij / h) U_j + d_i h f_t),
 * x+ = x + sum_i m_i U_i and the error estimate sum_i e_i U_i into ws->atry and ws->aerr; the
 * stages stay in ws->stage for the dense output. The first stage's slope f(t, x) is ws->afx when
 * *fx_valid (a rejected attempt's), else evaluated here and kept there. W's LU is taken again
 * whenever h differs from *h_lu (the substep it was taken at, 0: none).
 * Returns 0, 1 if rhs failed, 2 if W is singular. */
static int rled_sim_rod_attempt(rled_sim_work *ws, casadi_real t, casadi_real h, const casadi_real *x,
                                casadi_real *fx_valid, casadi_real *h_lu) {
  casadi_real hg = h * rled_rod_gamma, *stage[RLED_SIM_ROD_STAGES];
  casadi_int i, j;
  for (i = 0; i < RLED_SIM_ROD_STAGES; ++i) stage[i] = ws->stage + i * RLED_SIM_NX;
  if (!(*h_lu > 0.0) || h != *h_lu) {
    *h_lu = 0.0;
    if (rled_sim_factor(ws, hg, h_lu + 1)) return 2;
    for (j = 0; j < RLED_SIM_NX; ++j) ws->dinv[j] = 1.0 / (1.0 + hg * ws->lam[j]);
    *h_lu = h;
  }
  for (i = 0; i < RLED_SIM_ROD_STAGES; ++i) {
    if (rled_sim_stage_slope(ws, i, stage, rled_rod_a[i], rled_rod_C[i], t + rled_rod_c[i] * h, x, fx_valid)) return 1;
    for (j = 0; j < RLED_SIM_NX; ++j) ws->af[j] = hg * (ws->af[j] + ws->ag[j] / h + rled_rod_d[i] * h * ws->ft[j]);
    rled_sim_solve_w(ws, hg, ws->af, stage[i]);
  }
  for (j = 0; j < RLED_SIM_NX; ++j) {
    casadi_real xn = x[j], e = 0.0;
    for (i = 0; i < RLED_SIM_ROD_STAGES; ++i) {
      xn += rled_rod_m[i] * ws->stage[i * RLED_SIM_NX + j];
      e += rled_rod_e[i] * ws->stage[i * RLED_SIM_NX + j];
    }
    ws->atry[j] = xn;
    ws->aerr[j] = e;
  }
  return 0;
}

/* Rodas5P's dense output at tg of the last accepted substep from (tp, px) to (ta, ax), its stages in
 * ws->stage: (1 - th) px + th (ax + (1 - th) (K0 + th (K1 + th K2))), K = H U (codegen.schemes). */
static void rled_sim_rod_dense(const rled_sim_work *ws, casadi_real tp, casadi_real ta, casadi_real tg,
                               casadi_real *out) {
  casadi_real th = (tg - tp) / (ta - tp), k[3];
  casadi_int i, j, r;
  for (j = 0; j < RLED_SIM_NX; ++j) {
    for (r = 0; r < 3; ++r) {
      k[r] = 0.0;
      for (i = 0; i < RLED_SIM_ROD_STAGES; ++i) k[r] += rled_rod_H[r][i] * ws->stage[i * RLED_SIM_NX + j];
    }
    out[j] = (1.0 - th) * ws->px[j] + th * (ws->ax[j] + (1.0 - th) * (k[0] + th * (k[1] + th * k[2])));
  }
}
#else
/* One attempt of ROS34PW2 from (t, x) over h with T already set: ws->atry and ws->aerr. The
 * first stage's slope f(t, x) does not depend on h: it is ws->afx when *fx_valid (a rejected
 * attempt's, or the dense output's), else evaluated here and kept there.
 * Returns 0, 1 if rhs failed, 2 if W is singular. */
static int rled_sim_ros_attempt(rled_sim_work *ws, casadi_real t, casadi_real h, const casadi_real *x,
                                casadi_real *fx_valid, casadi_real *h_lu) {
  casadi_real *stage[4]; /* k1..k4: ROS34PW2's four stages */
  casadi_real hf = *h_lu, hg;
  casadi_int i, j;
  stage[0] = ws->k1;
  stage[1] = ws->k2;
  stage[2] = ws->k3;
  stage[3] = ws->k4;
  /* W = 1 - h gamma T' with T' = (hf/h) T, a W-method's matrix like any other: the LU taken at
   * the substep hf serves while h stays within rled_sim_w_reuse of it (and T is unchanged). */
  if (!(hf > 0.0) || fabs(h - hf) > rled_sim_w_reuse * hf) {
    hf = h;
    *h_lu = 0.0;
    if (RLED_SIM_STIFF_N > 0 && rled_sim_factor(ws, hf * rled_ros_gamma, h_lu + 1)) return 2;
    for (j = 0; j < RLED_SIM_NX; ++j) ws->dinv[j] = 1.0 / (1.0 + hf * rled_ros_gamma * ws->lam[j]);
    *h_lu = hf;
  }
  hg = hf * rled_ros_gamma;
  for (i = 0; i < RLED_ROS_STAGES; ++i) {
    if (rled_sim_stage_slope(ws, i, stage, rled_ros_a[i], rled_ros_g[i], t + rled_ros_c[i] * h, x, fx_valid)) return 1;
    if (i > 0) {
      rled_sim_apply_t(ws, ws->ag, ws->xt);
      for (j = 0; j < RLED_SIM_NX; ++j) ws->af[j] = h * ws->af[j] + hf * ws->xt[j];
    } else {
      for (j = 0; j < RLED_SIM_NX; ++j) ws->af[j] *= h;
    }
    rled_sim_solve_w(ws, hg, ws->af, stage[i]);
  }
  for (j = 0; j < RLED_SIM_NX; ++j) {
    casadi_real xn = x[j], e = 0.0;
    for (i = 0; i < RLED_ROS_STAGES; ++i) {
      xn += rled_ros_b[i] * stage[i][j];
      e += rled_ros_e[i] * stage[i][j];
    }
    ws->atry[j] = xn;
    ws->aerr[j] = e;
  }
  return 0;
}
#endif

/* The error estimate's size, r_j = |err_j| / (atol + rtol max(|x_j|, |xn_j|)): max_j r_j
 * (tol[4] == 0) or the root mean square sqrt(sum_j r_j^2 / NX) (tol[4] == 1, cvodes' weighted
 * RMS norm); +Inf when not finite. */
static casadi_real rled_sim_error_norm(const rled_sim_work *ws, const casadi_real *x, const casadi_real *tol) {
  casadi_int j;
  casadi_real worst = 0.0, sum = 0.0, scale, r;
  for (j = 0; j < RLED_SIM_NX; ++j) {
    scale = tol[1] + tol[0] * fmax(fabs(x[j]), fabs(ws->atry[j]));
    r = fabs(ws->aerr[j]) / scale;
    if (!(r <= worst)) worst = r; /* also catches NaN */
    sum += r * r;
  }
  if (!isfinite(worst)) return INFINITY;
  return tol[4] > 0.0 ? sqrt(sum / (casadi_real)RLED_SIM_NX) : worst;
}

#if !RLED_SIM_RODAS
/* Cubic Hermite interpolation at time tg of the last accepted substep, from (tp, px, pfx) to
 * (ta, ax, afx) (Hairer, Norsett, Wanner I, II.6), into out. Returns 1 when it is not to be
 * trusted: when it differs from the quadratic through both ends with the end's slope by more
 * than the tolerance (the error norm of rled_sim_error_norm), as where the slopes at the two ends
 * disagree (a kink of a saturation, a stiff transient); 0 otherwise. */
static int rled_sim_dense(const rled_sim_work *ws, casadi_real tp, casadi_real ta, casadi_real tg,
                          const casadi_real *tol, casadi_real *out) {
  casadi_int j;
  casadi_real h = ta - tp, th = (tg - tp) / h, d, quad, r, worst = 0.0, sum = 0.0;
  for (j = 0; j < RLED_SIM_NX; ++j) {
    d = ws->ax[j] - ws->px[j];
    out[j] = ws->px[j] + th * d +
             th * (th - 1.0) * ((1.0 - 2.0 * th) * d + (th - 1.0) * h * ws->pfx[j] + th * h * ws->afx[j]);
    quad = ws->px[j] + th * d + th * (th - 1.0) * (h * ws->afx[j] - d);
    r = fabs(out[j] - quad) / (tol[1] + tol[0] * fmax(fabs(ws->px[j]), fabs(ws->ax[j])));
    if (!(r <= worst)) worst = r;
    sum += r * r;
  }
  if (!isfinite(worst)) return 1;
  return (tol[4] > 0.0 ? sqrt(sum / (casadi_real)RLED_SIM_NX) : worst) > 1.0;
}
#endif

/* First substep of a run (Hairer, Norsett, Wanner I, II.4): 0.01 |x| / |f(t, x)| in the
 * tolerance's weighted max norm, 1e-6 s when either is tiny, at most dt. */
static int rled_sim_first_substep(rled_sim_work *ws, casadi_real t, const casadi_real *x, casadi_real dt,
                                  const casadi_real *tol, casadi_real *h) {
  casadi_int j;
  casadi_real d0 = 0.0, d1 = 0.0, w;
  if (rled_sim_call(rled_sim_f_rhs, ws->mem_rhs, ws, &t, x, ws->s, ws->af, 0)) return 1;
  for (j = 0; j < RLED_SIM_NX; ++j) {
    w = tol[1] + tol[0] * fabs(x[j]);
    d0 = fmax(d0, fabs(x[j]) / w);
    d1 = fmax(d1, fabs(ws->af[j]) / w);
  }
  *h = (d0 < 1e-5 || d1 < 1e-5 || !isfinite(d1)) ? 1e-6 : 0.01 * d0 / d1;
  *h = fmin(*h, dt);
  return 0;
}

#define RLED_SIM_T_EVERY 4
/* Advance over the grid step [t, t + dt] into ws->xn. The substeps are the integrator's own: they
 * land on the grid only when tol[6] == 0 or the state may change at grid points (noise rows);
 * otherwise they run across it and the grid point is the cubic Hermite interpolant of the
 * substep that covers it (rled_sim_dense; the slopes at both ends are the substeps' first stages,
 * so it costs no evaluation). adapt: [0] the next substep (0 at a run's start: chosen here),
 * [1] accepted and [2] rejected substeps, [3] accepted substeps since T was last evaluated
 * (-1: never), [4] the integrator's time ta (its state in ws->ax), [5] the previous substep's
 * start tp (ws->px), [6] 1 when ws->afx = f(ta, ax), [7] the last accepted error norm (0: none,
 * the PI controller's memory), [8] the substep W's LU was taken at (0: none; it serves while
 * the substep stays within rled_sim_w_reuse of it, see rled_sim_ros_attempt); all carried across
 * calls with T, its LU, ax, afx, px and pfx (in w).
 * A W-method keeps its order with a lagged T, so T is evaluated again only every
 * RLED_SIM_T_EVERY accepted substeps and after a rejection (a layer entered since, say).
 * Step size: the elementary controller h*0.9 err^(-1/3) (tol[5] == 0) or Gustafsson's PI
 * controller h*0.9 err^(-0.7/3) err_prev^(0.4/3) after an accepted substep whose error is near
 * the tolerance (err > 0.1; far below it the elementary one lets the substep grow) (tol[5] == 1),
 * within [0.2, 5] h, never growing right after a rejection. */
static int rled_sim_advance(rled_sim_work *ws, casadi_real tg, int land, const casadi_real *decay,
                            const casadi_real *tol, casadi_real *adapt, casadi_int *info);

static int rled_sim_adaptive(rled_sim_work *ws, casadi_real t, casadi_real dt, const casadi_real *x,
                             const casadi_real *decay, const casadi_real *tol, casadi_real *adapt,
                             casadi_int *info) {
  const int land = !(tol[6] > 0.0) || RLED_SIM_NOISE_N > 0;
  casadi_real h = adapt[0];
  if (land || !(h > 0.0)) { /* the integrator starts from the grid's state */
    memcpy(ws->ax, x, sizeof(casadi_real) * RLED_SIM_NX);
    adapt[4] = t;
    adapt[6] = 0.0;
  }
  if (!(h > 0.0)) {
    adapt[7] = 0.0;
    if (tol[3] > 0.0) {
      h = tol[3];
    } else if (rled_sim_first_substep(ws, t, x, dt, tol, &h)) {
      info[1] = RLED_SIM_FN_RHS;
      return RLED_SIM_EVAL_FAILED;
    }
    adapt[0] = h;
  }
  return rled_sim_advance(ws, t + dt, land, decay, tol, adapt, info);
}

/* Substeps from the integrator's state (adapt[4], ws->ax) until it reaches tg, then ws->xn. */
static int rled_sim_advance(rled_sim_work *ws, casadi_real tg, int land, const casadi_real *decay,
                            const casadi_real *tol, casadi_real *adapt, casadi_int *info) {
  const casadi_real safety = 0.9, grow = 5.0, shrink = 0.2;
  const casadi_real h_max = tol[2] > 0.0 ? tol[2] : INFINITY;
  const casadi_real dt = tg - adapt[4];
  casadi_real h = adapt[0], hh, rem, err, fac, ta;
  int last, rejected = 0, status, same;
  ta = adapt[4];
  while (ta < tg) {
    h = fmin(h, h_max);
    rem = tg - ta;
    if (land) {
      last = h >= rem * (1.0 - 1e-12);
      hh = last ? rem : (h > 0.5 * rem ? 0.5 * rem : h); /* no sliver of a substep before the grid */
    } else {
      last = fabs(h - rem) <= 1e-9 * h; /* a substep ending on the grid point lands on it */
      hh = last ? rem : h;
    }
    if (!(hh > 1e-14 * fmax(fabs(ta), dt))) {
      adapt[0] = hh;
      return RLED_SIM_STEP_FAILED;
    }
    if (RLED_SIM_RODAS ? !(adapt[3] == 0.0) /* Rodas5P: J at every substep's start, kept across rejections */
                       : rejected || !(adapt[3] >= 0.0 && adapt[3] < RLED_SIM_T_EVERY)) { /* T is lagged */
      status = rled_sim_t_matrix(ws, ta, ws->ax, hh, decay, info, &same);
      if (status) return status;
      adapt[3] = 0.0;
      adapt[8] = 0.0; /* a new T: a new LU, its pattern found again unless T's nonzeros are the recorded ones */
      if (!same) adapt[9] = 0.0;
    }
#if RLED_SIM_RODAS
    status = rled_sim_rod_attempt(ws, ta, hh, ws->ax, &adapt[6], &adapt[8]);
#else
    status = rled_sim_ros_attempt(ws, ta, hh, ws->ax, &adapt[6], &adapt[8]);
#endif
    if (status == 1) {
      info[1] = RLED_SIM_FN_RHS;
      return RLED_SIM_EVAL_FAILED;
    }
    err = status ? INFINITY : rled_sim_error_norm(ws, ws->ax, tol);
    fac = err > 0.0 ? safety * pow(err, -rled_step_exp) : grow;
    if (err <= 1.0) {
      if (tol[5] > 0.0 && !rejected && adapt[7] > 0.0 && err > 0.1) { /* PI near the tolerance */
        fac = safety * pow(err, -rled_step_pi_err) * pow(adapt[7], rled_step_pi_prev);
      }
      fac = fmin(grow, fmax(shrink, fac));
      memcpy(ws->px, ws->ax, sizeof(casadi_real) * RLED_SIM_NX);
      memcpy(ws->pfx, ws->afx, sizeof(casadi_real) * RLED_SIM_NX);
      memcpy(ws->ax, ws->atry, sizeof(casadi_real) * RLED_SIM_NX);
      adapt[5] = ta;
      adapt[6] = 0.0;
      adapt[7] = fmax(err, 1e-4);
      ta = last ? tg : ta + hh;
      adapt[4] = ta;
      adapt[1] += 1.0;
      adapt[3] += 1.0;
      if (rejected) fac = fmin(fac, 1.0);
      /* a substep cut to reach the grid does not shrink the next one */
      h = (hh < h && fac >= 1.0) ? fmax(h, hh * fac) : hh * fac;
      rejected = 0;
    } else {
      fac = fmin(grow, fmax(shrink, fac));
      adapt[2] += 1.0;
      h = hh * fmin(fac, 0.9);
      rejected = 1;
    }
  }
  adapt[0] = h;
  if (ta == tg) {
    memcpy(ws->xn, ws->ax, sizeof(casadi_real) * RLED_SIM_NX);
    return RLED_SIM_OK;
  }
#if RLED_SIM_RODAS
  (void)decay;
  rled_sim_rod_dense(ws, adapt[5], ta, tg, ws->xn); /* the method's own dense output, of order 4 */
  return RLED_SIM_OK;
#else
  if (!(adapt[6] > 0.0)) { /* the next substep's first stage, taken now for the interpolant */
    if (rled_sim_call(rled_sim_f_rhs, ws->mem_rhs, ws, &ta, ws->ax, ws->s, ws->afx, 0)) {
      info[1] = RLED_SIM_FN_RHS;
      return RLED_SIM_EVAL_FAILED;
    }
    adapt[6] = 1.0;
  }
  if (rled_sim_dense(ws, adapt[5], ta, tg, tol, ws->xn)) {
    /* the interpolant is not to be trusted over this substep (a kink of the right-hand side, say,
     * where the slopes at its ends disagree): back to its start, and a substep landing on tg */
    memcpy(ws->ax, ws->px, sizeof(casadi_real) * RLED_SIM_NX);
    memcpy(ws->afx, ws->pfx, sizeof(casadi_real) * RLED_SIM_NX);
    adapt[4] = adapt[5];
    adapt[6] = 1.0;
    adapt[1] -= 1.0;
    adapt[2] += 1.0;
    return rled_sim_advance(ws, tg, 1, decay, tol, adapt, info);
  }
  return RLED_SIM_OK;
#endif
}
#endif

#if RLED_SIM_NOISE_N > 0
#include <stdint.h>
/* SplitMix64's output function (Steele, Lea, Flood 2014). */
static uint64_t rled_sim_mix(uint64_t z) {
  z += 0x9E3779B97F4A7C15ULL;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

/* Standard normal number `index` of row j for `seed`: Box-Muller (cosine branch) on two
 * SplitMix64 numbers of the counter 2*(index*N + j) (+1) from the seed's own stream. */
static casadi_real rled_sim_normal(uint64_t seed, uint64_t index, casadi_int j) {
  const casadi_real two_pi = 6.283185307179586476925286766559;
  uint64_t base = rled_sim_mix(seed), c = 2u * (index * (uint64_t)RLED_SIM_NOISE_N + (uint64_t)j);
  casadi_real u1 = ((casadi_real)(rled_sim_mix(base + c) >> 11) + 0.5) * (1.0 / 9007199254740992.0);
  casadi_real u2 = (casadi_real)(rled_sim_mix(base + c + 1u) >> 11) * (1.0 / 9007199254740992.0);
  return sqrt(-2.0 * log(u1)) * cos(two_pi * u2);
}

/* Write draw `index` into the noise entries of p. */
static void rled_sim_draw(casadi_real *p, casadi_int index) {
  casadi_int j;
  uint64_t seed = (uint64_t)p[RLED_SIM_NOISE_SEED_ROW];
  for (j = 0; j < RLED_SIM_NOISE_N; ++j) p[RLED_SIM_NOISE_ROW + j] = rled_sim_normal(seed, (uint64_t)index, j);
}

/* The draw of step k: continuous mode k / every (none when every is 0), sampled mode k /
 * sample_every at a sample instant; -1 when the entries keep their values. */
static casadi_int rled_sim_draw_index(const casadi_real *p, int mode, casadi_int k, casadi_int sample_every) {
  casadi_int every = (casadi_int)p[RLED_SIM_NOISE_EVERY_ROW];
  if (every < 1) return -1;
  if (mode == RLED_SIM_CONTINUOUS) return k / every;
  return k % sample_every == 0 ? k / sample_every : -1;
}
#endif

/* Refresh the noise entries of p for step k (nothing without them). */
static void rled_sim_noise(casadi_real *p, int mode, casadi_int k, casadi_int sample_every) {
#if RLED_SIM_NOISE_N > 0
  casadi_int index = rled_sim_draw_index(p, mode, k, sample_every);
  if (index >= 0) rled_sim_draw(p, index);
#else
  (void)p;
  (void)mode;
  (void)k;
  (void)sample_every;
#endif
}

/* 1 if some component is NaN/Inf or exceeds its bound. */
static int rled_sim_out_of_bounds(const casadi_real *x, const casadi_real *bound) {
  casadi_int j;
  for (j = 0; j < RLED_SIM_NX; ++j) {
    if (!isfinite(x[j]) || fabs(x[j]) > bound[j]) return 1;
  }
  return 0;
}

/* Append one log row (t, x, outputs(t, x, s)); s is the held vector the next step will use
 * (0 when there is none); returns a status code. */
static int rled_sim_log(rled_sim_work *ws, casadi_real t, const casadi_real *x,
                        const casadi_real *s, casadi_real *log_t, casadi_real *log_x,
                        casadi_real *log_y, casadi_int log_capacity, casadi_int *n_logged,
                        casadi_int *info) {
  casadi_int row = *n_logged;
  if (row >= log_capacity) return RLED_SIM_BAD_CALL;
  log_t[row] = t;
  memcpy(log_x + row * RLED_SIM_NX, x, sizeof(casadi_real) * RLED_SIM_NX);
#if RLED_SIM_HAS_OUTPUTS
  if (rled_sim_call(rled_sim_f_outputs, ws->mem_outputs, ws, &t, x, s,
                    log_y + row * RLED_SIM_NY, 0)) {
    info[1] = RLED_SIM_FN_OUTPUTS;
    return RLED_SIM_EVAL_FAILED;
  }
#else
  (void)ws;
  (void)s;
  (void)log_y;
  (void)info;
#endif
  *n_logged = row + 1;
  return RLED_SIM_OK;
}

/* Sizes and capabilities of this library; see RLED_SIM_INFO_*. */
void rled_sim_info(casadi_int *out) {
  out[RLED_SIM_INFO_ABI] = RLED_SIM_ABI_VERSION;
  out[RLED_SIM_INFO_NX] = RLED_SIM_NX;
  out[RLED_SIM_INFO_NS] = RLED_SIM_NS;
  out[RLED_SIM_INFO_NXP] = RLED_SIM_NXP;
  out[RLED_SIM_INFO_NXC] = RLED_SIM_NXC;
  out[RLED_SIM_INFO_NU] = RLED_SIM_NU;
  out[RLED_SIM_INFO_NY] = RLED_SIM_NY;
  out[RLED_SIM_INFO_SZ_W] = RLED_SIM_SCRATCH + RLED_SIM_SZ_W;
  out[RLED_SIM_INFO_SZ_IW] = RLED_SIM_ISCRATCH + RLED_SIM_SZ_IW;
  out[RLED_SIM_INFO_INT_SIZE] = (casadi_int)sizeof(casadi_int);
  out[RLED_SIM_INFO_REAL_SIZE] = (casadi_int)sizeof(casadi_real);
  out[RLED_SIM_INFO_MODES] = RLED_SIM_HAS_CONTINUOUS + 2 * RLED_SIM_HAS_SAMPLED;
  out[RLED_SIM_INFO_NP] = RLED_SIM_NP;
}

/* The held vector s at (t, x) for a log row of the continuous mode (what the next step holds),
 * written to ws->s; 0 in the sampled mode or without hold. Sets *status on failure. */
static const casadi_real *rled_sim_log_hold(rled_sim_work *ws, int mode, casadi_real t,
                                            const casadi_real *x, casadi_real dt,
                                            casadi_int *info, int *status) {
  *status = RLED_SIM_OK;
#if RLED_SIM_HAS_HOLD
  if (mode == RLED_SIM_CONTINUOUS) {
    if (rled_sim_call(rled_sim_f_hold, ws->mem_hold, ws, &t, x, &dt, ws->s, 0)) {
      info[1] = RLED_SIM_FN_HOLD;
      *status = RLED_SIM_EVAL_FAILED;
    }
    return ws->s;
  }
#else
  (void)ws;
  (void)t;
  (void)x;
  (void)dt;
  (void)info;
#endif
  (void)mode;
  return 0;
}

/* Accept the step k -> k + 1 held in ws->xn: check the bound, copy it to x and log it on
 * the log grid; returns a status code. */
static int rled_sim_accept(rled_sim_work *ws, int mode, casadi_int k, casadi_int log_every,
                           casadi_int sample_every, casadi_real t0, casadi_real dt, casadi_real *x,
                           const casadi_real *bound, casadi_real *log_t, casadi_real *log_x,
                           casadi_real *log_y, casadi_int log_capacity, casadi_int *n_logged,
                           casadi_real *x_fail, casadi_int *info) {
  casadi_real t;
  const casadi_real *held;
  int status;
  if (rled_sim_out_of_bounds(ws->xn, bound)) {
    memcpy(x_fail, ws->xn, sizeof(casadi_real) * RLED_SIM_NX);
    info[0] = k + 1;
    return RLED_SIM_DIVERGED;
  }
  memcpy(x, ws->xn, sizeof(casadi_real) * RLED_SIM_NX);
  info[0] = k + 1;
  rled_sim_noise(ws->par, mode, k + 1, sample_every); /* the draw the next step uses */
  if ((k + 1) % log_every != 0) return RLED_SIM_OK;
  t = t0 + (casadi_real)(k + 1) * dt;
  held = rled_sim_log_hold(ws, mode, t, x, dt, info, &status);
  if (status) return status;
  return rled_sim_log(ws, t, x, held, log_t, log_x, log_y, log_capacity, n_logged, info);
}

#if RLED_SIM_HAS_CONTINUOUS
/* One fixed step of the continuous mode from (t, x) into ws->xn: the hold and the rates at the
 * step's start, then the exponential RK4 step with them held. With RLED_SIM_SPLIT >= 0, a step
 * whose hold sets s[RLED_SIM_SPLIT] > 0.5 (a switching component enters its surface inside it)
 * is taken as RLED_SIM_SPLIT_STEPS substeps, each with its own hold and rates. */
static int rled_sim_fixed_step(rled_sim_work *ws, casadi_real t, casadi_real dt, const casadi_real *x,
                               const casadi_real *coef, const casadi_real *decay, casadi_int *info) {
  const casadi_real *step_coef = coef, *step_decay = decay;
#if RLED_SIM_HAS_HOLD
  if (rled_sim_call(rled_sim_f_hold, ws->mem_hold, ws, &t, x, &dt, ws->s, 0)) {
    info[1] = RLED_SIM_FN_HOLD;
    return RLED_SIM_EVAL_FAILED;
  }
#if RLED_SIM_SPLIT >= 0
  if (ws->s[RLED_SIM_SPLIT] > 0.5) {
    casadi_int j;
    casadi_real h = dt / (casadi_real)RLED_SIM_SPLIT_STEPS, ts;
    memcpy(ws->ax, x, sizeof(casadi_real) * RLED_SIM_NX); /* ax: the adaptive scheme's, free here */
    for (j = 0; j < RLED_SIM_SPLIT_STEPS; ++j) {
      ts = t + (casadi_real)j * h;
      if (rled_sim_call(rled_sim_f_hold, ws->mem_hold, ws, &ts, ws->ax, &h, ws->s, 0)) {
        info[1] = RLED_SIM_FN_HOLD;
        return RLED_SIM_EVAL_FAILED;
      }
#if RLED_SIM_HAS_LINEAR
      if (rled_sim_call(rled_sim_f_linear, ws->mem_linear, ws, &ts, ws->ax, &h, ws->lam, 0)) {
        info[1] = RLED_SIM_FN_LINEAR;
        return RLED_SIM_EVAL_FAILED;
      }
      step_decay = ws->lam;
#endif
      rled_sim_coefficients(step_decay, h, ws->coef);
      if (rled_sim_step(rled_sim_f_rhs, ws->mem_rhs, ws, RLED_SIM_NX, ts, h, ws->ax, ws->s, ws->coef, step_decay,
                        ws->xn)) {
        info[1] = RLED_SIM_FN_RHS;
        return RLED_SIM_EVAL_FAILED;
      }
      memcpy(ws->ax, ws->xn, sizeof(casadi_real) * RLED_SIM_NX);
    }
    return RLED_SIM_OK;
  }
#endif
#endif
#if RLED_SIM_HAS_LINEAR
  if (rled_sim_call(rled_sim_f_linear, ws->mem_linear, ws, &t, x, &dt, ws->lam, 0)) {
    info[1] = RLED_SIM_FN_LINEAR;
    return RLED_SIM_EVAL_FAILED;
  }
  rled_sim_coefficients(ws->lam, dt, ws->coef);
  step_coef = ws->coef;
  step_decay = ws->lam;
#endif
  if (rled_sim_step(rled_sim_f_rhs, ws->mem_rhs, ws, RLED_SIM_NX, t, dt, x, ws->s, step_coef, step_decay,
                    ws->xn)) {
    info[1] = RLED_SIM_FN_RHS;
    return RLED_SIM_EVAL_FAILED;
  }
  return RLED_SIM_OK;
}
#endif

/* The time loop proper; see rled_sim_run. */
static int rled_sim_loop(rled_sim_work *ws, int mode, casadi_int k0, casadi_int n,
                         casadi_int log_every, casadi_int sample_every, casadi_real t0,
                         casadi_real dt, int log_initial, casadi_real *x, casadi_real *u,
                         const casadi_real *bound, const casadi_real *coef,
                         const casadi_real *decay, const casadi_real *tol, casadi_real *adapt,
                         casadi_real *log_t, casadi_real *log_x, casadi_real *log_y,
                         casadi_int log_capacity, casadi_int *n_logged, casadi_real *x_fail,
                         casadi_int *info) {
  casadi_int i, k;
  casadi_real t;
  const casadi_real *held;
  int status;

  (void)sample_every; /* unused when the library has no sampled mode */
  rled_sim_noise(ws->par, mode, k0, sample_every);
  if (log_initial) {
    t = t0 + (casadi_real)k0 * dt;
    held = rled_sim_log_hold(ws, mode, t, x, dt, info, &status);
    if (status) return status;
    status = rled_sim_log(ws, t, x, held, log_t, log_x, log_y, log_capacity, n_logged, info);
    if (status) return status;
  }

  if (mode == RLED_SIM_CONTINUOUS) {
#if RLED_SIM_HAS_CONTINUOUS
    const int adaptive = tol[0] > 0.0; /* no hold then: every step by accepted substeps */
    (void)u;
    if (adaptive && RLED_SIM_HAS_HOLD) return RLED_SIM_BAD_CALL;
    for (i = 0; i < n; ++i) {
      k = k0 + i;
      t = t0 + (casadi_real)k * dt;
      rled_sim_noise(ws->par, mode, k, sample_every);
      if (adaptive) {
        status = rled_sim_adaptive(ws, t, dt, x, decay, tol, adapt, info);
        if (status) info[0] = k;
      } else {
        status = rled_sim_fixed_step(ws, t, dt, x, coef, decay, info);
      }
      if (status) return status;
      status = rled_sim_accept(ws, mode, k, log_every, sample_every, t0, dt, x, bound, log_t, log_x,
                               log_y, log_capacity, n_logged, x_fail, info);
      if (status) return status;
    }
    return RLED_SIM_OK;
#else
    return RLED_SIM_BAD_CALL;
#endif
  }

  if (mode == RLED_SIM_SAMPLED) {
#if RLED_SIM_HAS_SAMPLED
    casadi_int j;
    casadi_real ts = (casadi_real)sample_every * dt;
    casadi_real *xc = x + RLED_SIM_NXP;
    casadi_real *xcn = ws->xn + RLED_SIM_NXP;
    (void)adapt;
    if (tol[0] > 0.0) return RLED_SIM_BAD_CALL; /* the adaptive scheme is the continuous mode's */
    for (i = 0; i < n; ++i) {
      k = k0 + i;
      t = t0 + (casadi_real)k * dt;
      if (k % sample_every == 0) {
        rled_sim_noise(ws->par, mode, k, sample_every);
#if RLED_SIM_DELAY_ROW >= 0
        if (ws->par[RLED_SIM_DELAY_ROW] != 0.0) { /* apply the previous sample's command, keep this one */
          if (rled_sim_call(rled_sim_f_controller, ws->mem_controller, ws, &t, x, xc, ws->k1, ws->dxc)) {
            info[1] = RLED_SIM_FN_CONTROLLER;
            return RLED_SIM_EVAL_FAILED;
          }
          for (j = 0; j < RLED_SIM_NU; ++j) {
            u[j] = u[RLED_SIM_NU + j];
            u[RLED_SIM_NU + j] = ws->k1[j];
          }
        } else
#endif
        if (rled_sim_call(rled_sim_f_controller, ws->mem_controller, ws, &t, x, xc, u, ws->dxc)) {
          info[1] = RLED_SIM_FN_CONTROLLER;
          return RLED_SIM_EVAL_FAILED;
        }
        for (j = 0; j < RLED_SIM_NXC; ++j) xcn[j] = xc[j] + ts * ws->dxc[j];
      } else {
        for (j = 0; j < RLED_SIM_NXC; ++j) xcn[j] = xc[j];
      }
      if (rled_sim_step(rled_sim_f_plant, ws->mem_plant, ws, RLED_SIM_NXP, t, dt, x, u, coef, decay,
                        ws->xn)) {
        info[1] = RLED_SIM_FN_PLANT;
        return RLED_SIM_EVAL_FAILED;
      }
      status = rled_sim_accept(ws, mode, k, log_every, sample_every, t0, dt, x, bound, log_t, log_x,
                               log_y, log_capacity, n_logged, x_fail, info);
      if (status) return status;
    }
    return RLED_SIM_OK;
#else
    return RLED_SIM_BAD_CALL;
#endif
  }
  return RLED_SIM_BAD_CALL;
}

#define RLED_SIM_CHECKOUT(F, SLOT) \
  do {                            \
    F##_incref();                 \
    ws.SLOT = F##_checkout();     \
  } while (0)
#define RLED_SIM_RELEASE(F, SLOT) \
  do {                            \
    F##_release(ws.SLOT);         \
    F##_decref();                 \
  } while (0)

/*
 * Advance n steps from global step index k0 (time t0 + k0*dt, t0 = the run's start time).
 *   mode         RLED_SIM_CONTINUOUS or RLED_SIM_SAMPLED
 *   x[NX]        in: state at step k0; out: state at the last good step
 *   u[2*NU]      in/out: the held control and, with a delay, the command pending for the next
 *                sample (sampled mode; carried across calls)
 *   par[NP]      in/out: the run-time parameters p (the noise entries receive the draws)
 *   bound[NX]    divergence bound per component (may be +Inf)
 *   coef[6*NX]   the scheme's coefficients for this dt (codegen/schemes.py: E, E2, A, F1, F2, F3)
 *   decay[NX]    the rates of the linear part the scheme integrates exactly (0: plain RK4);
 *                with a linear function (continuous mode) the rates lam = linear(t, x, dt) are
 *                taken at the start of every step instead and the coefficients computed here
 *   log_*        log arrays with log_capacity rows; rows are written at index *n_logged
 *                onwards, after every step k+1 with (k+1) % log_every == 0, plus the state
 *                at k0 first if log_initial
 *   tol[TOL_LEN] rtol, atol, largest and first substep (<= 0: none, chosen) of the adaptive scheme
 *                (continuous mode; rtol <= 0: the fixed step), then its options: the error norm
 *                (0 max, 1 RMS), the step controller (0 elementary, 1 PI), the substeps (0 land on
 *                every grid point, 1 cross it, the grid by dense output), one spare
 *   adapt[ADAPT_LEN] in/out: the adaptive scheme's next substep (0 at a run's start), accepted and
 *                rejected substeps, substeps since its W matrix (kept in w) was evaluated (-1 at a
 *                run's start), its time, the last substep's start, whether its slope is kept, the
 *                last error norm, the substep of W's LU (0: none) and whether the LU's pattern is
 *                recorded for the present T (rled_sim_adaptive);
 *                carried across calls, with w; unused by the fixed step
 *   x_fail[NX]   out: the offending state when RLED_SIM_DIVERGED is returned
 *   info[2]      out: [0] steps completed since the run start (global index of x on return,
 *                or of x_fail on divergence); [1] id of a failing function
 *   w, iw        work arrays sized by rled_sim_info
 * Returns RLED_SIM_OK, RLED_SIM_DIVERGED, RLED_SIM_EVAL_FAILED, RLED_SIM_BAD_CALL or
 * RLED_SIM_STEP_FAILED (the adaptive substep fell below 1e-14 of the time; info[0] is the step).
 */
int rled_sim_run(int mode, casadi_int k0, casadi_int n, casadi_int log_every,
                 casadi_int sample_every, casadi_real t0, casadi_real dt, int log_initial,
                 casadi_real *x, casadi_real *u, casadi_real *par, const casadi_real *bound,
                 const casadi_real *coef, const casadi_real *decay, const casadi_real *tol,
                 casadi_real *adapt, casadi_real *log_t, casadi_real *log_x, casadi_real *log_y,
                 casadi_int log_capacity, casadi_int *n_logged, casadi_real *x_fail,
                 casadi_int *info, casadi_real *w, casadi_int *iw) {
  rled_sim_work ws;
  int status;

  info[0] = k0;
  info[1] = RLED_SIM_FN_NONE;
  if (n < 0 || log_every < 1 || sample_every < 1 || !(dt > 0.0)) return RLED_SIM_BAD_CALL;
  if (tol[0] > 0.0 && !(tol[1] > 0.0)) return RLED_SIM_BAD_CALL;
  memset(&ws, 0, sizeof ws);
  ws.par = par;
  ws.piv = iw;
  ws.lnz = ws.piv + RLED_SIM_STIFF_N;
  ws.unz = ws.lnz + RLED_SIM_STIFF_N * (1 + RLED_SIM_STIFF_N);
  ws.jnz = ws.unz + RLED_SIM_STIFF_N * (1 + RLED_SIM_STIFF_N);
  ws.inv = ws.jnz + RLED_SIM_STIFF_N * (1 + RLED_SIM_NX);
  ws.ops = ws.inv + RLED_SIM_STIFF_N;
  ws.jnz_rec = ws.ops + 1 + RLED_SIM_OPS_MAX;
  ws.iw = iw + RLED_SIM_ISCRATCH;
  (void)ws.jnz_rec; /* used only with a stiff block */
  { /* the scratch, in front of CasADi's work vector: 18 vectors of NX, then the rest */
    casadi_real **state_sized[18] = {&ws.k1,   &ws.k2, &ws.k3,  &ws.k4, &ws.xa,  &ws.xt,
                                     &ws.xn,   &ws.lam, &ws.ay, &ws.af, &ws.ag,  &ws.atry,
                                     &ws.aerr, &ws.ax, &ws.afx, &ws.px, &ws.pfx, &ws.dinv};
    casadi_real *next = w;
    int j;
    for (j = 0; j < 18; ++j) {
      *state_sized[j] = next;
      next += RLED_SIM_NX;
    }
    ws.coef = next; /* 6 NX */
    ws.s = ws.coef + 6 * RLED_SIM_NX;
    ws.dxc = ws.s + RLED_SIM_NS;
    ws.jac = ws.dxc + RLED_SIM_NXC;
    ws.lu = ws.jac + RLED_SIM_STIFF_N * RLED_SIM_NX;
    ws.stage = ws.lu + RLED_SIM_STIFF_N * (RLED_SIM_STIFF_N + 1); /* after the LU and its solve's vector */
    ws.ft = ws.stage + RLED_SIM_ROD_STAGES * RLED_SIM_NX;
  }
  ws.w = w + RLED_SIM_SCRATCH;
#if RLED_SIM_HAS_CONTINUOUS
  RLED_SIM_CHECKOUT(rled_sim_f_rhs, mem_rhs);
#endif
#if RLED_SIM_HAS_HOLD
  RLED_SIM_CHECKOUT(rled_sim_f_hold, mem_hold);
#endif
#if RLED_SIM_HAS_LINEAR
  RLED_SIM_CHECKOUT(rled_sim_f_linear, mem_linear);
#endif
#if RLED_SIM_HAS_STIFF
  RLED_SIM_CHECKOUT(rled_sim_f_stiff, mem_stiff);
#endif
#if RLED_SIM_HAS_SAMPLED
  RLED_SIM_CHECKOUT(rled_sim_f_plant, mem_plant);
  RLED_SIM_CHECKOUT(rled_sim_f_controller, mem_controller);
#endif
#if RLED_SIM_HAS_OUTPUTS
  RLED_SIM_CHECKOUT(rled_sim_f_outputs, mem_outputs);
#endif
  status = rled_sim_loop(&ws, mode, k0, n, log_every, sample_every, t0, dt, log_initial, x, u,
                         bound, coef, decay, tol, adapt, log_t, log_x, log_y, log_capacity, n_logged,
                         x_fail, info);
#if RLED_SIM_HAS_OUTPUTS
  RLED_SIM_RELEASE(rled_sim_f_outputs, mem_outputs);
#endif
#if RLED_SIM_HAS_SAMPLED
  RLED_SIM_RELEASE(rled_sim_f_controller, mem_controller);
  RLED_SIM_RELEASE(rled_sim_f_plant, mem_plant);
#endif
#if RLED_SIM_HAS_STIFF
  RLED_SIM_RELEASE(rled_sim_f_stiff, mem_stiff);
#endif
#if RLED_SIM_HAS_LINEAR
  RLED_SIM_RELEASE(rled_sim_f_linear, mem_linear);
#endif
#if RLED_SIM_HAS_HOLD
  RLED_SIM_RELEASE(rled_sim_f_hold, mem_hold);
#endif
#if RLED_SIM_HAS_CONTINUOUS
  RLED_SIM_RELEASE(rled_sim_f_rhs, mem_rhs);
#endif
  return status;
}
