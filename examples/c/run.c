/* The closed loop of an exported controller, in C (docs/embedded.md):
 *
 *     ./run T
 *
 * simulates the controller's plants exactly (zero-order hold on u and d, the matrices
 * Phi = e^{A dt}, Gamma = int_0^dt e^{As} ds B, Delta = int_0^dt e^{As} ds that `oism export --c`
 * wrote beside the controller) from the design's x(0), with gamma = 0, for T seconds (default:
 * the design horizon), and prints one line per sample: `t u_1 ... u_m` (%.17g).
 *
 * The controller runs through the oism-ffi C ABI (oism.h) from the exported static tables with its
 * state in `storage` below: no allocation. The plant arithmetic is done in the order of oism's
 * simulator (crates/oism-design/src/simulate/plant.rs), so that this program and
 * `oism.simulate(ctrl, x0, gamma=oism.Constant(0.0), T=T).u` agree to rounding.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "oism_controller.h"

/* a . b as oism_core::num::dot: one sum below 8 terms, else four partial sums. */
static double dot(const double *a, const double *b, size_t n) {
    if (n < 8) {
        double s = 0.0;
        for (size_t i = 0; i < n; i++) s += a[i] * b[i];
        return s;
    }
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    size_t i = 0;
    for (; i + 4 <= n; i += 4) {
        s0 += a[i] * b[i];
        s1 += a[i + 1] * b[i + 1];
        s2 += a[i + 2] * b[i + 2];
        s3 += a[i + 3] * b[i + 3];
    }
    double r = (s0 + s2) + (s1 + s3);
    for (; i < n; i++) r += a[i] * b[i];
    return r;
}

/* out = M x for a row-major r x c block. */
static void mat_vec(const double *m, const double *x, double *out, size_t r, size_t c) {
    for (size_t i = 0; i < r; i++) out[i] = c == 1 ? m[i] * x[0] : dot(m + i * c, x, c);
}

static void output(const double *x, double *y) {
    size_t c_off = 0;
    for (size_t a = 0; a < OISM_N_PLANTS; a++) {
        size_t o = OISM_PLANT_X_OFFSETS[a], na = OISM_PLANT_X_OFFSETS[a + 1] - o;
        size_t oy = OISM_PLANT_Y_OFFSETS[a], pa = OISM_PLANT_Y_OFFSETS[a + 1] - oy;
        mat_vec(OISM_PLANT_C + c_off, x + o, y + oy, pa, na);
        c_off += pa * na;
    }
}

/* x <- Phi x + Gamma u + Delta d, plant by plant. */
static void advance(double *x, const double *u, const double *d) {
    double xn[OISM_N];
    size_t sq = 0, g = 0;
    for (size_t a = 0; a < OISM_N_PLANTS; a++) {
        size_t o = OISM_PLANT_X_OFFSETS[a], na = OISM_PLANT_X_OFFSETS[a + 1] - o;
        double *out = xn + o;
        mat_vec(OISM_PLANT_PHI + sq, x + o, out, na, na);
        /* Gamma u by columns (oism applies blocks of fewer than 32 rows so). */
        for (size_t j = 0; j < OISM_M; j++)
            for (size_t i = 0; i < na; i++) out[i] += OISM_PLANT_GAMMA[g + i * OISM_M + j] * u[j];
#if OISM_PLANT_D_CONSTANT
        (void)d;
        for (size_t i = 0; i < na; i++) out[i] += OISM_PLANT_DELTA_D[o + i];
#else
        for (size_t i = 0; i < na; i++)
            out[i] += na == 1 ? OISM_PLANT_DELTA[sq] * d[o] : dot(OISM_PLANT_DELTA + sq + i * na, d + o, na);
#endif
        sq += na * na;
        g += na * OISM_M;
    }
    for (size_t i = 0; i < OISM_N; i++) x[i] = xn[i];
}

/* The controller's state: caller storage, sized by the exporter (oism_state_len). */
static oism_real storage[OISM_STATE_LEN];

int main(int argc, char **argv) {
    double horizon = OISM_HORIZON;
    if (argc > 2) {
        fprintf(stderr, "usage: %s [T]\n", argv[0]);
        return 2;
    }
    if (argc == 2) {
        char *end = NULL;
        horizon = strtod(argv[1], &end);
        if (end == argv[1] || *end != '\0' || !(horizon >= 0.0) || !isfinite(horizon)) {
            fprintf(stderr, "%s: T must be a finite number >= 0, got '%s'\n", argv[0], argv[1]);
            return 2;
        }
    }
    if (OISM_CONTROLLER_STATE_LEN(&OISM_CONTROLLER) != OISM_STATE_LEN) {
        fprintf(stderr, "%s: the tables do not validate (oism_state_len = 0)\n", argv[0]);
        return 1;
    }
    size_t steps = (size_t)round(horizon / OISM_DT);
    double x[OISM_N], y[OISM_P], u[OISM_M], d[OISM_N];
    oism_real yr[OISM_P], ur[OISM_M], xt0[OISM_N];
    for (size_t i = 0; i < OISM_N; i++) {
        x[i] = OISM_X0[i];
        xt0[i] = (oism_real)OISM_X_TILDE0[i];
        d[i] = 0.0;
    }
    output(x, y);
    for (size_t i = 0; i < OISM_P; i++) yr[i] = (oism_real)y[i];
    int status = OISM_CONTROLLER_INIT(&OISM_CONTROLLER, storage, OISM_STATE_LEN, yr, xt0);
    if (status != OISM_OK) {
        fprintf(stderr, "%s: oism_init: %s\n", argv[0], oism_status_name(status));
        return 1;
    }
    for (size_t j = 0; j <= steps; j++) {
        double t = (double)j * OISM_DT;
        if (j > 0) {
            output(x, y);
            for (size_t i = 0; i < OISM_P; i++) yr[i] = (oism_real)y[i];
        }
        status = OISM_CONTROLLER_STEP(&OISM_CONTROLLER, storage, OISM_STATE_LEN, j, yr, ur);
        if (status != OISM_OK) {
            fprintf(stderr, "%s: oism_step at sample %zu (t = %g): %s\n", argv[0], j, t,
                    oism_status_name(status));
            return 1;
        }
        printf("%.17g", t);
        for (size_t i = 0; i < OISM_M; i++) {
            u[i] = (double)ur[i];
            printf(" %.17g", u[i]);
        }
        printf("\n");
        if (j == steps) break;
#if !OISM_PLANT_D_CONSTANT
        oism_real dr[OISM_N];
        OISM_CONTROLLER_KNOWN_INPUT(&OISM_CONTROLLER, t, dr);
        for (size_t i = 0; i < OISM_N; i++) d[i] = (double)dr[i];
#endif
        advance(x, u, d);
    }
    return 0;
}
