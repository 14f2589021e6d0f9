/* Condensing of the Gauss-Newton QP of swmrctl's OCP, numerically, in O(N^2) flops.
 *
 * The stage blocks (from one compiled CasADi function of (w_bar, p)) are
 *   x_{j+1} = A_j x_j + B_j u_j - h_{j+1}  (delta form, delta x_0 = -h_0),
 *   cost   sum_j ||r_j + Rx_j dx_j + Ru_j du_j||^2, given as Qxx = Rx'Rx, Qux = Ru'Rx, Quu = Ru'Ru,
 *          qx = Rx'r, qu = Ru'r per node (node N: no input),
 *   rows   g_r + Gx_r dx_n(r) + Gu_r du_n(r) of every inequality row r (n(r) its node).
 * With dx_j = G_j du + c_j (G_j: NX x nu, nonzero in its first NU j columns only):
 *   H = 2 (sum_j G_j'Qxx_j G_j + K + K' + blkdiag Quu_j), K's block row j = Qux_j G_j,
 *   f = 2 (sum_j G_j'(Qxx_j c_j + qx_j) + E_j'(Qux_j c_j + qu_j)),
 * and sum_j G_j'Qxx_j G_j has block row i = B_i' Z_{i+1}, Z_j = Qxx_j G_j + A_j' Z_{j+1}, Z_N = Qxx_N G_N
 * (so that no N^3 sum is formed). Every matrix is row-major. Only the lower block triangle of H is
 * computed; the upper one is its mirror.
 *
 * Every product is an output row times a few (NX, NU) input rows: each output entry is summed in
 * registers and written once. Entries beyond a row's support (G_j's columns from NU j on, X's beyond its
 * diagonal, an inequality row's beyond its node) are never written: the caller zeroes the arrays once.
 * The two entry points are also compiled for AVX2 and FMA, where gcc can choose at load time (target_clones).
 * At N = 40 (MPO-700) this condensing and factorisation take 0.04 and 0.11 ms, against 0.13 and 0.38 ms with
 * one axpy (two loads and a store per multiply-add) per input row.
 */
#include <string.h>

#define NX 6
#define NU 3

/* x86-64-v3 (AVX2, FMA) beside the baseline, picked by the CPU at load time (gcc 12 dispatches on the ISA level) */
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 12 && defined(__x86_64__) && defined(__linux__)
#define HOT __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define HOT
#endif

typedef struct {
    int N, ng, nb;  /* nb: the number of inputs of du with a finite box */
    const int *row_node, *box;  /* ng: the node of each inequality row; nb: those inputs */
    const double *A, *B, *h;  /* N x NX x NX, N x NX x NU, (N+1) x NX */
    const double *Qxx, *Qux, *Quu, *qx, *qu;  /* (N+1) x NX x NX, N x NU x NX, N x NU x NU, (N+1) x NX, N x NU */
    const double *Gx, *Gu, *g;  /* ng x NX, ng x NU, ng */
    const double *lbg, *ubg, *lbu, *ubu, *u_bar;  /* ng, ng, nu, nu, nu */
    double *M;  /* nw x nu: rows of every dx_j (G_j; after swmrctl_factor, in v), then du's (X, written there) */
    double *m;  /* nw: c_j, then zeros */
    double *H, *f;  /* nu x nu, nu */
    double *lower, *upper;  /* nu + ng: the box of du, then the rows' bounds on C du (C = J_g M's rows in du) */
    double *Z;  /* work, 2 x NX x nu */
    double *L, *A_v, *f_v;  /* swmrctl_factor's: nu x nu, (nb + ng) x nu, nu */
    double *lower_v, *upper_v;  /* nb + ng: the bounds of A_v v (the box's at `box`, then the rows') */
    const int *node_order;  /* nw: the place in w of each entry of delta_w in node order */
    const double *v, *w_guess;  /* swmrctl_recover's input: nu, nw */
    double *w, *slack;  /* its output: nw, ng */
} condense_data;

/* out[k] (+)= sum_{b < NX} c[cs b] in[nu b + k] for k in [0, w): one output row from NX input rows */
static inline void mix6(double *restrict out, const double *c, int cs, const double *restrict in, int nu, int w,
                        int add) {
    const double c0 = c[0], c1 = c[cs], c2 = c[2 * cs], c3 = c[3 * cs], c4 = c[4 * cs], c5 = c[5 * cs];
    const double *i0 = in, *i1 = in + nu, *i2 = in + 2 * nu, *i3 = in + 3 * nu, *i4 = in + 4 * nu, *i5 = in + 5 * nu;
    for (int k = 0; k < w; ++k) {
        const double s = c0 * i0[k] + c1 * i1[k] + c2 * i2[k] + c3 * i3[k] + c4 * i4[k] + c5 * i5[k];
        out[k] = add ? out[k] + s : s;
    }
}

/* out[k] += sum_{q < NU} c[q] X[nu (r + q) + k] over each X row's support: k <= r + q */
static inline void mix3_x(double *restrict out, const double *c, const double *restrict X, int nu, int r) {
    const double c0 = c[0], c1 = c[1], c2 = c[2];
    const double *x0 = X + nu * r, *x1 = x0 + nu, *x2 = x1 + nu;
    for (int k = 0; k <= r; ++k) out[k] += c0 * x0[k] + c1 * x1[k] + c2 * x2[k];
    out[r + 1] += c1 * x1[r + 1] + c2 * x2[r + 1];
    out[r + 2] += c2 * x2[r + 2];
}

HOT int swmrctl_condense(condense_data *d) {
    const int N = d->N, nu = NU * N, ng = d->ng;
    double *M = d->M, *m = d->m, *H = d->H, *f = d->f, *Z = d->Z, *Zn = d->Z + NX * nu;
    double z[NX], t[NX];
    /* forward: G_{j+1} = A_j G_j + [0 B_j 0], c_{j+1} = A_j c_j - h_{j+1} */
    for (int a = 0; a < NX; ++a) m[a] = -d->h[a];
    for (int j = 0; j < N; ++j) {
        const double *A = d->A + NX * NX * j, *B = d->B + NX * NU * j;
        const double *G = M + NX * nu * j, *c = m + NX * j;
        double *Gn = M + NX * nu * (j + 1), *cn = m + NX * (j + 1);
        const int cols = NU * j;
        for (int a = 0; a < NX; ++a) {
            double *row = Gn + nu * a;
            mix6(row, A + NX * a, 1, G, nu, cols, 0);
            for (int k = 0; k < NU; ++k) row[cols + k] = B[NU * a + k];
            double s = -d->h[NX * (j + 1) + a];
            for (int b = 0; b < NX; ++b) s += A[NX * a + b] * c[b];
            cn[a] = s;
        }
    }
    for (int k = 0; k < nu; ++k) m[NX * (N + 1) + k] = 0.0;
    /* backward: Z = Qxx_N G_N, z = Qxx_N c_N + qx_N */
    {
        const double *Q = d->Qxx + NX * NX * N, *G = M + NX * nu * N, *c = m + NX * N;
        for (int a = 0; a < NX; ++a) {
            mix6(Z + nu * a, Q + NX * a, 1, G, nu, nu, 0);
            double s = d->qx[NX * N + a];
            for (int b = 0; b < NX; ++b) s += Q[NX * a + b] * c[b];
            z[a] = s;
        }
    }
    for (int j = N - 1; j >= 0; --j) {
        const double *A = d->A + NX * NX * j, *B = d->B + NX * NU * j;
        const double *Qxx = d->Qxx + NX * NX * j, *Qux = d->Qux + NU * NX * j, *Quu = d->Quu + NU * NU * j;
        const double *G = M + NX * nu * j, *c = m + NX * j;
        const int cols = NU * j, width = NU * (j + 1);  /* G_j's nonzero columns; block row j's lower part */
        for (int a = 0; a < NU; ++a) {
            double *row = H + nu * (NU * j + a);
            mix6(row, B + a, NU, Z, nu, width, 0);  /* B_j' Z_{j+1} */
            mix6(row, Qux + NX * a, 1, G, nu, cols, 1);  /* + Qux_j G_j */
            for (int k = 0; k < NU; ++k) row[cols + k] += Quu[NU * a + k];
            double s = d->qu[NU * j + a];
            for (int b = 0; b < NX; ++b) s += B[NU * b + a] * z[b] + Qux[NX * a + b] * c[b];
            f[NU * j + a] = 2.0 * s;
        }
        /* Z = Qxx_j G_j + A_j' Z (only its first NU j columns are read from here on), z likewise */
        for (int a = 0; a < NX; ++a) {
            double s = d->qx[NX * j + a];
            for (int b = 0; b < NX; ++b) s += Qxx[NX * a + b] * c[b] + A[NX * b + a] * z[b];
            t[a] = s;
        }
        memcpy(z, t, sizeof z);
        if (cols == 0) continue;
        for (int a = 0; a < NX; ++a) {
            mix6(Zn + nu * a, Qxx + NX * a, 1, G, nu, cols, 0);
            mix6(Zn + nu * a, A + a, NX, Z, nu, cols, 1);
        }
        double *swap = Z;
        Z = Zn;
        Zn = swap;
    }
    /* H = 2 (lower triangle), mirrored */
    for (int r = 0; r < nu; ++r) {
        for (int k = 0; k < r; ++k) {
            const double v = 2.0 * H[nu * r + k];
            H[nu * r + k] = v;
            H[nu * k + r] = v;
        }
        H[nu * r + r] *= 2.0;
    }
    /* the rows' bounds: C_r du + g_hat_r, g_hat_r = g_r + Gx_r c_n (C_r = Gx_r G_n + Gu_r E_n: swmrctl_factor's) */
    for (int r = 0; r < ng; ++r) {
        const int n = d->row_node[r];
        const double *Gx = d->Gx + NX * r, *c = m + NX * n;
        double s = d->g[r];
        for (int b = 0; b < NX; ++b) s += Gx[b] * c[b];
        d->lower[nu + r] = d->lbg[r] - s;
        d->upper[nu + r] = d->ubg[r] - s;
    }
    for (int k = 0; k < nu; ++k) {
        d->lower[k] = d->lbu[k] - d->u_bar[k];
        d->upper[k] = d->ubu[k] - d->u_bar[k];
    }
    for (int b = 0; b < d->nb; ++b) {
        d->lower_v[b] = d->lower[d->box[b]];
        d->upper_v[b] = d->upper[d->box[b]];
    }
    memcpy(d->lower_v + d->nb, d->lower + nu, sizeof(double) * ng);
    memcpy(d->upper_v + d->nb, d->upper + nu, sizeof(double) * ng);
    return 0;
}

/* The QP in v = L du, with H = L'L (L lower triangular, factored from the last variable on): its
 * Hessian is the identity, which DAQP takes as it is, with no factorisation or row transform of its own.
 * With X = L^-1 (lower triangular: row i has support [0, i]) and Y_j = G_j X (the state rows in v,
 * Y_{j+1} = A_j Y_j + B_j X_{[NU j, NU j + NU)}, support [0, NU j) like G_j), each inequality row
 * Gx_r G_n + Gu_r E_n becomes Gx_r Y_n + Gu_r X_{[NU n, NU n + NU)}: NX + NU input rows of its support,
 * instead of a triangular solve of it. Writes L (row-major), A_v (the rows of X at `box`, then the inequality
 * rows in v), f_v = X'f, and M in v: delta w = M v + m (the state rows Y_j over G_j, the input rows X).
 * Returns 0, or 1 where H is not positive definite. */

#define CB 8  /* pivots per block of the factorisation: rows above a block are updated once per block */
#define RB 4  /* rows of X = L^-1 formed together */
#define KB 8  /* columns of those rows held in registers */

/* H = L'L from the last variable on, in place in L (H's lower triangle on entry): pivot j gives row j of
 * L (L_jj = sqrt(W_jj), L_jk = W_jk / L_jj, k < j), and the rows i < j lose L_ji L_j[0, i]. The pivots go in
 * blocks of CB: inside a block one by one, then every row above it once, by all of the block's pivots. */
static inline int reverse_cholesky(double *L, int nu) {
    for (int j1 = nu; j1 > 0; j1 -= CB) {
        const int j0 = j1 > CB ? j1 - CB : 0;
        for (int j = j1 - 1; j >= j0; --j) {
            double *Lj = L + nu * j;
            const double s = Lj[j];
            if (!(s > 0.0)) return 1;
            const double Ljj = __builtin_sqrt(s), inv = 1.0 / Ljj;
            Lj[j] = Ljj;
            for (int k = 0; k < j; ++k) Lj[k] *= inv;
            for (int i = j0; i < j; ++i) {
                double *Li = L + nu * i;
                const double a = Lj[i];
                for (int k = 0; k <= i; ++k) Li[k] -= a * Lj[k];
            }
        }
        if (j0 == 0) break;  /* only the first block (j0 = 0) may be short, and no row is above it */
        const double *P = L + nu * j0;  /* the block's rows of L */
        for (int i = 0; i < j0; ++i) {
            double a[CB];
            for (int q = 0; q < CB; ++q) a[q] = P[nu * q + i];
            double *Li = L + nu * i;
            for (int k = 0; k <= i; ++k) {
                double s = 0.0;
                for (int q = 0; q < CB; ++q) s += a[q] * P[nu * q + k];
                Li[k] -= s;
            }
        }
    }
    return 0;
}

/* X = L^-1 row by row, from L X = I: X_i = (e_i - sum_{j<i} L_ij X_j) / L_ii. RB rows at a time: their sums
 * over the rows j above the block, KB columns at a time in registers; then the block's own rows in turn.
 * X's rows beyond their diagonal are zero (never written) and are read as such. */
static inline void lower_inverse(const double *L, double *X, int nu) {
    for (int i0 = 0; i0 < nu; i0 += RB) {
        const int rows = nu - i0 < RB ? nu - i0 : RB;
        for (int k0 = 0; k0 < i0; k0 += KB) {  /* columns [k0, k0 + KB) of the rows j in [k0, i0) */
            const int w = i0 - k0 < KB ? i0 - k0 : KB;
            double acc[RB][KB] = {{0.0}};
            for (int j = k0; j < i0; ++j) {
                const double *Xj = X + nu * j + k0;
                for (int q = 0; q < RB; ++q) {
                    const double l = q < rows ? L[nu * (i0 + q) + j] : 0.0;
                    for (int kk = 0; kk < KB; ++kk) acc[q][kk] += l * Xj[kk];
                }
            }
            for (int q = 0; q < rows; ++q)
                for (int kk = 0; kk < w; ++kk) X[nu * (i0 + q) + k0 + kk] = -acc[q][kk];
        }
        for (int q = 0; q < rows; ++q) {
            const int i = i0 + q;
            double *Xi = X + nu * i;
            for (int k = i0; k <= i; ++k) Xi[k] = 0.0;
            for (int j = i0; j < i; ++j) {
                const double l = L[nu * i + j];
                const double *Xj = X + nu * j;
                for (int k = 0; k <= j; ++k) Xi[k] -= l * Xj[k];
            }
            Xi[i] += 1.0;
            const double inv = 1.0 / L[nu * i + i];
            for (int k = 0; k <= i; ++k) Xi[k] *= inv;
        }
    }
}

HOT int swmrctl_factor(condense_data *d) {
    const int N = d->N, nu = NU * N, ng = d->ng, nb = d->nb;
    double *L = d->L, *M = d->M;
    double *X = M + NX * (N + 1) * nu;  /* the input rows of M: du = X v */
    for (int i = 0; i < nu; ++i) memcpy(L + nu * i, d->H + nu * i, sizeof(double) * (i + 1));
    if (reverse_cholesky(L, nu)) return 1;
    lower_inverse(L, X, nu);
    /* Y_{j+1} = A_j Y_j + B_j X_{[NU j, NU j + NU)}, over G_{j+1} (Y_0 = G_0 = 0): support [0, NU j + NU) */
    for (int j = 0; j < N; ++j) {
        const double *A = d->A + NX * NX * j, *B = d->B + NX * NU * j, *Y = M + NX * nu * j;
        double *Yn = M + NX * nu * (j + 1);
        const int cols = NU * j;
        for (int a = 0; a < NX; ++a) {
            double *row = Yn + nu * a;
            mix6(row, A + NX * a, 1, Y, nu, cols, 0);
            for (int k = cols; k < cols + NU; ++k) row[k] = 0.0;
            mix3_x(row, B + NU * a, X, nu, cols);
        }
    }
    double *A_v = d->A_v;
    for (int b = 0; b < nb; ++b) memcpy(A_v + nu * b, X + nu * d->box[b], sizeof(double) * nu);
    for (int r = 0; r < ng; ++r) {
        const int n = d->row_node[r], cols = NU * n;
        double *row = A_v + nu * (nb + r);
        mix6(row, d->Gx + NX * r, 1, M + NX * nu * n, nu, cols, 0);
        if (n < N) {
            for (int k = cols; k < cols + NU; ++k) row[k] = 0.0;
            mix3_x(row, d->Gu + NU * r, X, nu, cols);
        }
    }
    double *f_v = d->f_v;
    memset(f_v, 0, sizeof(double) * nu);
    for (int i = 0; i < nu; ++i) {
        const double a = d->f[i], *Xi = X + nu * i;
        for (int k = 0; k <= i; ++k) f_v[k] += a * Xi[k];
    }
    return 0;
}

/* sum_{k < n} x_k y_k with four partial sums: the chain of dependent additions, not the multiplications, bounds
 * a dot product's speed */
static inline double dot(const double *x, const double *y, int n) {
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    int k = 0;
    for (; k + 4 <= n; k += 4) {
        s0 += x[k] * y[k];
        s1 += x[k + 1] * y[k + 1];
        s2 += x[k + 2] * y[k + 2];
        s3 += x[k + 3] * y[k + 3];
    }
    for (; k < n; ++k) s0 += x[k] * y[k];
    return (s0 + s1) + (s2 + s3);
}

/* DAQP's solution v back to the OCP: w = w_guess + M v + m (each row over its support, put in its place in w), and
 * each inequality row's slack max(0, A_v,r v - upper, lower - A_v,r v). Returns 1 where v is not finite. */
HOT int swmrctl_recover(condense_data *d) {
    const int N = d->N, nu = NU * N, ng = d->ng, nb = d->nb, states = NX * (N + 1);
    const double *v = d->v, *M = d->M, *m = d->m;
    for (int k = 0; k < nu; ++k)
        if (!(v[k] - v[k] == 0.0)) return 1;  /* NaN or inf */
    for (int i = 0; i < states + nu; ++i) {  /* Y_j's support [0, NU j); X's row k: [0, k] */
        const int width = i < states ? NU * (i / NX) : i - states + 1, at = d->node_order[i];
        d->w[at] = d->w_guess[at] + (m[i] + dot(M + nu * i, v, width));
    }
    for (int r = 0; r < ng; ++r) {
        const int n = d->row_node[r], width = n < N ? NU * n + NU : nu;
        const double row = dot(d->A_v + nu * (nb + r), v, width);
        const double above = row - d->upper_v[nb + r], below = d->lower_v[nb + r] - row;
        const double s = above > below ? above : below;
        d->slack[r] = s > 0.0 ? s : 0.0;
    }
    return 0;
}
