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
 *   continuous: s = hold(t, x, dt) and lam = linear(t, x, dt) (if given) once per step, then one step of exponential RK4
 *               (classical RK4 when the decay rates are zero) on dx = rhs(t, x, s) with s
 *               frozen over the four stages.
 *   sampled:    every sample_every steps (u, dxc) = controller(t, xp, xc), u held,
 *               xc <- xc + Ts*dxc (explicit Euler over Ts = sample_every*dt); between
 *               samples the same step on dxp = plant(t, xp, u) with step dt.
 * After every step the new state is checked: any NaN/Inf or |x_i| > bound_i stops the run
 * with RLED_SIM_DIVERGED, x keeps the last good state and x_fail receives the bad one.
 * Optional rows (codegen.sim_problem.DriverRows, -1 when absent): RLED_SIM_NOISE_N rows from
 * RLED_SIM_NOISE_ROW receive standard normal draws (continuous: draw k / every at step k;
 * sampled: draw k / sample_every at each sample instant), and in the sampled mode a non-zero
 * row RLED_SIM_DELAY_ROW applies each command one sample later (u[NU..2NU) holds it meanwhile).
 *
 * Memory: no allocation here. The caller passes the state, the log arrays (already sized
 * for the rows this call may write) and one work array of rled_sim_info()[RLED_SIM_INFO_SZ_W]
 * reals and one of [RLED_SIM_INFO_SZ_IW] integers. No static mutable data: calls on distinct
 * buffers may run concurrently.
 */

#include <math.h>
#include <string.h>

#define RLED_SIM_ABI_VERSION 2

/* Status codes returned by rled_sim_run. */
#define RLED_SIM_OK 0
#define RLED_SIM_DIVERGED 1
#define RLED_SIM_EVAL_FAILED 2
#define RLED_SIM_BAD_CALL 3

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
#define RLED_SIM_INFO_LEN 12

/* Scratch reals used by the loop, placed in front of the CasADi work vector. */
#define RLED_SIM_SCRATCH (14 * RLED_SIM_NX + RLED_SIM_NS + RLED_SIM_NXC)

typedef int (*rled_sim_fn)(const casadi_real **arg, casadi_real **res, casadi_int *iw,
                           casadi_real *w, int mem);

/* RLED_SIM_SZ_ARG >= 3 and RLED_SIM_SZ_RES >= 2 are guaranteed by the configuration. */
typedef struct {
  const casadi_real *arg[RLED_SIM_SZ_ARG];
  casadi_real *res[RLED_SIM_SZ_RES];
  casadi_int *iw;
  casadi_real *w;
  casadi_real *k1, *k2, *k3, *k4, *xa, *xt, *xn, *lam, *coef, *s, *dxc;
  int mem_rhs, mem_hold, mem_plant, mem_controller, mem_outputs, mem_linear;
} rled_sim_work;

/* Evaluate f(a0, a1, a2) -> (r0, r1) with memory slot mem; f ignores arguments it lacks. */
static int rled_sim_call(rled_sim_fn f, int mem, rled_sim_work *ws, const casadi_real *a0,
                         const casadi_real *a1, const casadi_real *a2, casadi_real *r0,
                         casadi_real *r1) {
  ws->arg[0] = a0;
  ws->arg[1] = a1;
  ws->arg[2] = a2;
  ws->res[0] = r0;
  ws->res[1] = r1;
  return f(ws->arg, ws->res, ws->iw, ws->w, mem);
}

#if RLED_SIM_HAS_LINEAR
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

/* Write draw `index` into the noise rows of x. */
static void rled_sim_draw(casadi_real *x, casadi_int index) {
  casadi_int j;
  uint64_t seed = (uint64_t)x[RLED_SIM_NOISE_SEED_ROW];
  for (j = 0; j < RLED_SIM_NOISE_N; ++j) x[RLED_SIM_NOISE_ROW + j] = rled_sim_normal(seed, (uint64_t)index, j);
}

/* The draw of step k: continuous mode k / every (none when every is 0), sampled mode k /
 * sample_every at a sample instant; -1 when the rows keep their values. */
static casadi_int rled_sim_draw_index(const casadi_real *x, int mode, casadi_int k, casadi_int sample_every) {
  casadi_int every = (casadi_int)x[RLED_SIM_NOISE_EVERY_ROW];
  if (every < 1) return -1;
  if (mode == RLED_SIM_CONTINUOUS) return k / every;
  return k % sample_every == 0 ? k / sample_every : -1;
}
#endif

/* Refresh the noise rows for step k (nothing without noise rows). */
static void rled_sim_noise(casadi_real *x, int mode, casadi_int k, casadi_int sample_every) {
#if RLED_SIM_NOISE_N > 0
  casadi_int index = rled_sim_draw_index(x, mode, k, sample_every);
  if (index >= 0) rled_sim_draw(x, index);
#else
  (void)x;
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
  out[RLED_SIM_INFO_SZ_IW] = RLED_SIM_SZ_IW;
  out[RLED_SIM_INFO_INT_SIZE] = (casadi_int)sizeof(casadi_int);
  out[RLED_SIM_INFO_REAL_SIZE] = (casadi_int)sizeof(casadi_real);
  out[RLED_SIM_INFO_MODES] = RLED_SIM_HAS_CONTINUOUS + 2 * RLED_SIM_HAS_SAMPLED;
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
  rled_sim_noise(x, mode, k + 1, sample_every); /* a log row shows what the next step uses */
  if ((k + 1) % log_every != 0) return RLED_SIM_OK;
  t = t0 + (casadi_real)(k + 1) * dt;
  held = rled_sim_log_hold(ws, mode, t, x, dt, info, &status);
  if (status) return status;
  return rled_sim_log(ws, t, x, held, log_t, log_x, log_y, log_capacity, n_logged, info);
}

/* The time loop proper; see rled_sim_run. */
static int rled_sim_loop(rled_sim_work *ws, int mode, casadi_int k0, casadi_int n,
                         casadi_int log_every, casadi_int sample_every, casadi_real t0,
                         casadi_real dt, int log_initial, casadi_real *x, casadi_real *u,
                         const casadi_real *bound, const casadi_real *coef,
                         const casadi_real *decay, casadi_real *log_t, casadi_real *log_x,
                         casadi_real *log_y, casadi_int log_capacity, casadi_int *n_logged,
                         casadi_real *x_fail, casadi_int *info) {
  casadi_int i, k;
  casadi_real t;
  const casadi_real *held;
  int status;

  (void)sample_every; /* unused when the library has no sampled mode */
  rled_sim_noise(x, mode, k0, sample_every);
  if (log_initial) {
    t = t0 + (casadi_real)k0 * dt;
    held = rled_sim_log_hold(ws, mode, t, x, dt, info, &status);
    if (status) return status;
    status = rled_sim_log(ws, t, x, held, log_t, log_x, log_y, log_capacity, n_logged, info);
    if (status) return status;
  }

  if (mode == RLED_SIM_CONTINUOUS) {
#if RLED_SIM_HAS_CONTINUOUS
    const casadi_real *step_coef = coef, *step_decay = decay;
    (void)u;
    for (i = 0; i < n; ++i) {
      k = k0 + i;
      t = t0 + (casadi_real)k * dt;
      rled_sim_noise(x, mode, k, sample_every);
#if RLED_SIM_HAS_HOLD
      if (rled_sim_call(rled_sim_f_hold, ws->mem_hold, ws, &t, x, &dt, ws->s, 0)) {
        info[1] = RLED_SIM_FN_HOLD;
        return RLED_SIM_EVAL_FAILED;
      }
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
      if (rled_sim_step(rled_sim_f_rhs, ws->mem_rhs, ws, RLED_SIM_NX, t, dt, x, ws->s, step_coef,
                        step_decay, ws->xn)) {
        info[1] = RLED_SIM_FN_RHS;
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

  if (mode == RLED_SIM_SAMPLED) {
#if RLED_SIM_HAS_SAMPLED
    casadi_int j;
    casadi_real ts = (casadi_real)sample_every * dt;
    casadi_real *xc = x + RLED_SIM_NXP;
    casadi_real *xcn = ws->xn + RLED_SIM_NXP;
    for (i = 0; i < n; ++i) {
      k = k0 + i;
      t = t0 + (casadi_real)k * dt;
      if (k % sample_every == 0) {
        rled_sim_noise(x, mode, k, sample_every);
#if RLED_SIM_DELAY_ROW >= 0
        if (x[RLED_SIM_DELAY_ROW] != 0.0) { /* apply the previous sample's command, keep this one */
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
 *   bound[NX]    divergence bound per component (may be +Inf)
 *   coef[6*NX]   the scheme's coefficients for this dt (codegen/schemes.py: E, E2, A, F1, F2, F3)
 *   decay[NX]    the rates of the linear part the scheme integrates exactly (0: plain RK4);
 *                with a linear function (continuous mode) the rates lam = linear(t, x, dt) are
 *                taken at the start of every step instead and the coefficients computed here
 *   log_*        log arrays with log_capacity rows; rows are written at index *n_logged
 *                onwards, after every step k+1 with (k+1) % log_every == 0, plus the state
 *                at k0 first if log_initial
 *   x_fail[NX]   out: the offending state when RLED_SIM_DIVERGED is returned
 *   info[2]      out: [0] steps completed since the run start (global index of x on return,
 *                or of x_fail on divergence); [1] id of a failing function
 *   w, iw        work arrays sized by rled_sim_info
 * Returns RLED_SIM_OK, RLED_SIM_DIVERGED, RLED_SIM_EVAL_FAILED or RLED_SIM_BAD_CALL.
 */
int rled_sim_run(int mode, casadi_int k0, casadi_int n, casadi_int log_every,
                 casadi_int sample_every, casadi_real t0, casadi_real dt, int log_initial,
                 casadi_real *x, casadi_real *u, const casadi_real *bound,
                 const casadi_real *coef, const casadi_real *decay, casadi_real *log_t,
                 casadi_real *log_x, casadi_real *log_y, casadi_int log_capacity,
                 casadi_int *n_logged, casadi_real *x_fail, casadi_int *info, casadi_real *w,
                 casadi_int *iw) {
  rled_sim_work ws;
  int status;

  info[0] = k0;
  info[1] = RLED_SIM_FN_NONE;
  if (n < 0 || log_every < 1 || sample_every < 1 || !(dt > 0.0)) return RLED_SIM_BAD_CALL;
  memset(&ws, 0, sizeof ws);
  ws.iw = iw;
  ws.k1 = w;
  ws.k2 = ws.k1 + RLED_SIM_NX;
  ws.k3 = ws.k2 + RLED_SIM_NX;
  ws.k4 = ws.k3 + RLED_SIM_NX;
  ws.xa = ws.k4 + RLED_SIM_NX;
  ws.xt = ws.xa + RLED_SIM_NX;
  ws.xn = ws.xt + RLED_SIM_NX;
  ws.lam = ws.xn + RLED_SIM_NX;
  ws.coef = ws.lam + RLED_SIM_NX;
  ws.s = ws.coef + 6 * RLED_SIM_NX;
  ws.dxc = ws.s + RLED_SIM_NS;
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
#if RLED_SIM_HAS_SAMPLED
  RLED_SIM_CHECKOUT(rled_sim_f_plant, mem_plant);
  RLED_SIM_CHECKOUT(rled_sim_f_controller, mem_controller);
#endif
#if RLED_SIM_HAS_OUTPUTS
  RLED_SIM_CHECKOUT(rled_sim_f_outputs, mem_outputs);
#endif
  status = rled_sim_loop(&ws, mode, k0, n, log_every, sample_every, t0, dt, log_initial, x, u,
                         bound, coef, decay, log_t, log_x, log_y, log_capacity, n_logged, x_fail, info);
#if RLED_SIM_HAS_OUTPUTS
  RLED_SIM_RELEASE(rled_sim_f_outputs, mem_outputs);
#endif
#if RLED_SIM_HAS_SAMPLED
  RLED_SIM_RELEASE(rled_sim_f_controller, mem_controller);
  RLED_SIM_RELEASE(rled_sim_f_plant, mem_plant);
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
