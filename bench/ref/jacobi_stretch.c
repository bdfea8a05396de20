/* C reference of one XPBD Jacobi sweep over distance (stretch) constraints, for bench/cloth.py.
 *
 * Same arithmetic as sdk.solve.cloth.constraints.StretchSet (method "jacobi"): per edge
 * C = |xi - xj| - rest, alpha = tension or compression compliance / h^2 by the sign of C,
 * dlam = (-C - alpha lam) / (wi + wj + alpha), lam += dlam; the corrections are summed per
 * vertex and applied scaled by w * relaxation / (number of edges at the vertex).
 *
 * Input (binary, little endian) on stdin: int32 N, E, passes; double h2, relaxation;
 * double x[N*3], w[N]; int32 edges[E*2]; double rest[E], at[E], ac[E].
 * Output on stdout: seconds for all passes, then the checksum sum(x).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static void *read_n(size_t size, size_t n) {
    void *p = malloc(size * (n ? n : 1));
    if (!p || fread(p, size, n, stdin) != n) { fprintf(stderr, "short input\n"); exit(2); }
    return p;
}

int main(void) {
    int hdr[3];
    double par[2];
    if (fread(hdr, sizeof(int), 3, stdin) != 3 || fread(par, sizeof(double), 2, stdin) != 2) return 2;
    int N = hdr[0], E = hdr[1], passes = hdr[2];
    double h2 = par[0], relax = par[1];
    double *x = read_n(sizeof(double), (size_t)N * 3), *w = read_n(sizeof(double), N);
    int *e = read_n(sizeof(int), (size_t)E * 2);
    double *rest = read_n(sizeof(double), E), *at = read_n(sizeof(double), E), *ac = read_n(sizeof(double), E);
    double *lam = calloc(E, sizeof(double)), *dx = calloc((size_t)N * 3, sizeof(double));
    double *scale = calloc(N, sizeof(double));
    for (int k = 0; k < E; k++) { scale[e[2 * k]] += 1; scale[e[2 * k + 1]] += 1; }
    for (int i = 0; i < N; i++) scale[i] = w[i] * relax / (scale[i] > 1 ? scale[i] : 1);
    struct timespec t0, t1;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t0);
    for (int p = 0; p < passes; p++) {
        for (int k = 0; k < E; k++) {
            int i = e[2 * k], j = e[2 * k + 1];
            double d0 = x[3 * i] - x[3 * j], d1 = x[3 * i + 1] - x[3 * j + 1], d2 = x[3 * i + 2] - x[3 * j + 2];
            double ln = sqrt(d0 * d0 + d1 * d1 + d2 * d2);
            double C = ln - rest[k];
            double alpha = (C > 0 ? at[k] : ac[k]) / h2;
            double dl = (-C - alpha * lam[k]) / (w[i] + w[j] + alpha + 1e-12);
            lam[k] += dl;
            double s = dl / (ln > 1e-12 ? ln : 1e-12);
            dx[3 * i] += s * d0; dx[3 * i + 1] += s * d1; dx[3 * i + 2] += s * d2;
            dx[3 * j] -= s * d0; dx[3 * j + 1] -= s * d1; dx[3 * j + 2] -= s * d2;
        }
        for (int i = 0; i < N; i++)
            for (int c = 0; c < 3; c++) { x[3 * i + c] += scale[i] * dx[3 * i + c]; dx[3 * i + c] = 0; }
    }
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t1);
    double sum = 0;
    for (int i = 0; i < 3 * N; i++) sum += x[i];
    printf("%.9f %.17g\n", (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec), sum);
    return 0;
}
