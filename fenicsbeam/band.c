/* Block LU of a block-banded matrix (fenicsbeam/band.py): A = (L + D)(I + W), with D the
 * diagonal blocks of the Schur complements, each factorised with partial pivoting, L strictly
 * block lower and W strictly block upper triangular, no pivoting across blocks (the
 * elimination of PETSc's block LU).
 *
 * Band storage: block row i holds the blocks of columns i - w ... i + w, each bs x bs row
 * major, at F + (i (2w + 1) + (j - i + w)) bs^2. The block size is a compile-time constant,
 * BLOCK_SIZE (the loops over a block unroll): a library per block size. GCC vectorises the
 * copies and the rows of each elimination step, not the block products or the triangular
 * solves (-fopt-info-vec: their blocks share one array).
 *
 * Two ends at once ("burn at both ends"): with a split m, the top rows 0 ... m - 1 are
 * eliminated downwards (LU) and the bottom rows n - 1 ... m + w upwards (UL), on two
 * threads, for no row of one touches a row of the other; the w separator rows
 * m ... m + w - 1 come last, reduced by both and then among themselves. That is the block LU
 * of the matrix reordered as top, bottom (reversed), separator, whose factors keep the
 * band: a bottom row k stores its upper blocks U_kj (j > k) as they were reduced and its
 * lower ones as W_kj = D_k^-1 A_kj (j < k). A split m = n is the one-ended LU.
 *
 * Zero blocks: in a band wider than one block (a P2 or P3 beam's nodes along it), many of
 * the band's blocks are zero and stay zero (an element's interior node couples only with
 * its element's nodes). A flag per block of the factor (nonzero, NULL for a band of one
 * block, where every block is used) says which may be nonzero: set for the matrix's
 * nonzero blocks when a row is loaded, and for every block a product is subtracted from.
 * The elimination and the solves skip the products and the solves of the zero blocks, whose
 * results would be zeros; the factor is the same but for the signs of some zeros.
 *
 * Plain C17 and POSIX threads, no Python or PETSc headers: loaded with ctypes.
 */
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <string.h>

#ifndef BLOCK_SIZE
#error "compile with -DBLOCK_SIZE=bs (1 to 8)"
#endif
#define BS BLOCK_SIZE

/* The helpers, inlined into each end's loops: GCC's own choice kept calls, and the one-ended
 * LU and solves were several per cent slower. */
#define INLINE static inline __attribute__((always_inline))

/* LU of D in place (rows swapped by piv; U's diagonal as reciprocals): 0, or 1 + the column
 * of a zero pivot. */
INLINE int getrf(double *restrict D, int *restrict piv)
{
  for (int k = 0; k < BS; ++k)
  {
    int p = k;
    double m = fabs(D[k * BS + k]);
    for (int i = k + 1; i < BS; ++i)
      if (fabs(D[i * BS + k]) > m)
      {
        m = fabs(D[i * BS + k]);
        p = i;
      }
    piv[k] = p;
    if (!(m > 0.0) || !isfinite(m))
      return k + 1;
    if (p != k)
      for (int j = 0; j < BS; ++j)
      {
        double t = D[k * BS + j];
        D[k * BS + j] = D[p * BS + j];
        D[p * BS + j] = t;
      }
    double d = 1.0 / D[k * BS + k];
    D[k * BS + k] = d; /* the pivot's reciprocal: the solves multiply */
    for (int i = k + 1; i < BS; ++i)
    {
      double f = D[i * BS + k] * d;
      D[i * BS + k] = f;
      for (int j = k + 1; j < BS; ++j)
        D[i * BS + j] -= f * D[k * BS + j];
    }
  }
  return 0;
}

/* B <- D^-1 B, for the BS columns of the block B. */
INLINE void getrs(const double *restrict D, const int *restrict piv, double *restrict B)
{
  for (int k = 0; k < BS; ++k)
    if (piv[k] != k)
      for (int j = 0; j < BS; ++j)
      {
        double t = B[k * BS + j];
        B[k * BS + j] = B[piv[k] * BS + j];
        B[piv[k] * BS + j] = t;
      }
  for (int k = 0; k < BS; ++k)
    for (int i = k + 1; i < BS; ++i)
    {
      double f = D[i * BS + k];
      for (int j = 0; j < BS; ++j)
        B[i * BS + j] -= f * B[k * BS + j];
    }
  for (int k = BS - 1; k >= 0; --k)
  {
    double d = D[k * BS + k];
    for (int j = 0; j < BS; ++j)
      B[k * BS + j] *= d;
    for (int i = 0; i < k; ++i)
    {
      double f = D[i * BS + k];
      for (int j = 0; j < BS; ++j)
        B[i * BS + j] -= f * B[k * BS + j];
    }
  }
}

/* b <- D^-1 b. */
INLINE void getrs1(const double *restrict D, const int *restrict piv, double *restrict b)
{
  for (int k = 0; k < BS; ++k)
    if (piv[k] != k)
    {
      double t = b[k];
      b[k] = b[piv[k]];
      b[piv[k]] = t;
    }
  for (int k = 0; k < BS; ++k)
    for (int i = k + 1; i < BS; ++i)
      b[i] -= D[i * BS + k] * b[k];
  for (int k = BS - 1; k >= 0; --k)
  {
    b[k] *= D[k * BS + k];
    for (int i = 0; i < k; ++i)
      b[i] -= D[i * BS + k] * b[k];
  }
}

/* The band's geometry, its BAIJ source and its factor. */
typedef struct
{
  int64_t n, w, m;                 /* block rows, band, split (m = n: one end) */
  const int32_t *ia, *ja;          /* the BAIJ pattern */
  const double *a;                 /* its values (blocks column major) */
  double *F;                       /* the factor, band storage */
  int32_t *pivots;                 /* D_k's row swaps, BS per block row */
  const int32_t *perm, *inv;       /* row k of the band is the matrix's perm[k], its block
                                      column j the band's inv[j] (NULL: the same) */
  uint8_t *nonzero;                /* per block of F: 0 if it is zero (NULL: none is) */
} band;

INLINE double *block(const band *B, int64_t k, int64_t j)
{
  return B->F + (k * (2 * B->w + 1) + (j - k + B->w)) * BS * BS;
}

/* The helpers below take "flagged", whether the band has flags (B->nonzero), as a constant:
 * each loop is compiled twice, with the flags and without (a band of one block, whose loops
 * then test nothing: with the tests, its LU and solves were slower). */

/* Whether block (k, j) of the factor may be nonzero. */
INLINE int live(const band *B, int flagged, int64_t k, int64_t j)
{
  return !flagged || B->nonzero[k * (2 * B->w + 1) + (j - k + B->w)];
}

/* Block (k, j) of the factor may be nonzero. */
INLINE void touch(const band *B, int flagged, int64_t k, int64_t j)
{
  if (flagged)
    B->nonzero[k * (2 * B->w + 1) + (j - k + B->w)] = 1;
}

INLINE int64_t lowest(const band *B, int64_t k) { return k > B->w ? k - B->w : 0; }

INLINE int64_t highest(const band *B, int64_t k)
{
  return k + B->w < B->n - 1 ? k + B->w : B->n - 1;
}

/* Block row k of the BAIJ arrays into the band, the blocks it lacks zeros: 0, or 1 if an
 * entry is not finite. */
INLINE int load(const band *B, int flagged, int64_t k)
{
  const int64_t w = B->w, b2 = BS * BS, source = B->perm ? B->perm[k] : k;
  double *row = block(B, k, k - w);
  double finite[BS] = {0.0}; /* sums of 0 v: 0, or NaN for an infinite or NaN entry */
  int64_t next = k - w;      /* the first block of the row not yet written */
  if (B->perm) /* (its blocks' columns out of order: the row zeroed first) */
  {
    memset(row, 0, (size_t)((2 * w + 1) * b2) * sizeof(double));
    next = k + w + 1;
  }
  for (int32_t e = B->ia[source]; e < B->ia[source + 1]; ++e)
  {
    const int64_t j = B->inv ? B->inv[B->ja[e]] : B->ja[e];
    if (j > next)
      memset(row + (next - k + w) * b2, 0, (size_t)((j - next) * b2) * sizeof(double));
    next = j + 1 > next ? j + 1 : next;
    double *restrict blk = row + (j - k + w) * b2;
    const double *restrict src = B->a + (int64_t)e * b2;
    for (int c = 0; c < BS; ++c)
      for (int r = 0; r < BS; ++r)
      {
        blk[r * BS + c] = src[c * BS + r];
        finite[r] += 0.0 * src[c * BS + r];
      }
  }
  if (k + w + 1 > next)
    memset(row + (next - k + w) * b2, 0, (size_t)((k + w + 1 - next) * b2) * sizeof(double));
  for (int r = 0; r < BS; ++r)
    if (finite[r] != 0.0)
      return 1;
  if (flagged) /* which of the row's blocks are nonzero */
    for (int64_t j = 0; j < 2 * w + 1; ++j)
    {
      const double *blk = row + j * b2;
      int64_t e = 0;
      while (e < b2 && blk[e] == 0.0)
        ++e;
      B->nonzero[k * (2 * w + 1) + j] = e < b2;
    }
  return 0;
}

/* C_kj -= F_ki F_ij for the blocks j from j0 to j1 of row k: the elimination of row i's
 * unknowns from row k (F_ki its multiplier, F_ij = D_i^-1 A_ij); nothing for a zero F_ki
 * or F_ij. */
INLINE void reduce(const band *B, int flagged, int64_t k, int64_t i, int64_t j0, int64_t j1)
{
  if (!live(B, flagged, k, i))
    return;
  const double *restrict L = block(B, k, i);
  for (int64_t j = j0; j <= j1; ++j)
  {
    if (!live(B, flagged, i, j))
      continue;
    touch(B, flagged, k, j);
    const double *restrict W = block(B, i, j);
    double *restrict C = block(B, k, j);
    for (int r = 0; r < BS; ++r)
      for (int q = 0; q < BS; ++q)
      {
        double f = L[r * BS + q];
        for (int c = 0; c < BS; ++c)
          C[r * BS + c] -= f * W[q * BS + c];
      }
  }
}

/* D_k factorised, and F_kj = D_k^-1 C_kj for j from j0 to j1 (not k): 0, or 1 + the
 * column of a zero pivot. */
INLINE int finish(const band *B, int flagged, int64_t k, int64_t j0, int64_t j1)
{
  double *D = block(B, k, k);
  int piv[BS];
  int zero = getrf(D, piv);
  if (zero)
    return zero;
  for (int r = 0; r < BS; ++r)
    B->pivots[k * BS + r] = piv[r];
  for (int64_t j = j0; j <= j1; ++j)
    if (j != k && live(B, flagged, k, j))
      getrs(D, piv, block(B, k, j));
  return 0;
}

/* 1 + the first unknown of row k: its failure (a non-finite entry, or a zero pivot). */
static int64_t failed(int64_t k, int zero) { return k * BS + (zero ? zero : 1); }

/* The top rows 0 ... m - 1, downwards: 0 or a failure. */
INLINE int64_t top_rows(const band *B, int flagged)
{
  for (int64_t k = 0; k < B->m; ++k)
  {
    if (load(B, flagged, k))
      return failed(k, 0);
    for (int64_t i = lowest(B, k); i < k; ++i)
      reduce(B, flagged, k, i, i + 1, highest(B, i));
    int zero = finish(B, flagged, k, k + 1, highest(B, k));
    if (zero)
      return failed(k, zero);
  }
  return 0;
}

/* The bottom rows n - 1 ... m + w, upwards: 0 or a failure. */
INLINE int64_t bottom_rows(const band *B, int flagged)
{
  for (int64_t k = B->n - 1; k >= B->m + B->w; --k)
  {
    if (load(B, flagged, k))
      return failed(k, 0);
    for (int64_t i = highest(B, k); i > k; --i)
      reduce(B, flagged, k, i, lowest(B, i), i - 1);
    int zero = finish(B, flagged, k, lowest(B, k), k - 1);
    if (zero)
      return failed(k, zero);
  }
  return 0;
}

/* The separator rows m ... m + w - 1: reduced by the top rows and the bottom ones, then
 * among themselves. 0 or a failure. */
INLINE int64_t separator_rows(const band *B, int flagged)
{
  const int64_t m = B->m, s = m + B->w < B->n ? m + B->w : B->n;
  for (int64_t k = m; k < s; ++k)
  {
    if (load(B, flagged, k))
      return failed(k, 0);
    for (int64_t i = lowest(B, k); i < m; ++i)
      reduce(B, flagged, k, i, i + 1, highest(B, i));
    for (int64_t i = highest(B, k); i >= s; --i)
      reduce(B, flagged, k, i, lowest(B, i), i - 1);
    for (int64_t i = m; i < k; ++i)
      reduce(B, flagged, k, i, i + 1, s - 1);
    int zero = finish(B, flagged, k, k + 1, s - 1);
    if (zero)
      return failed(k, zero);
  }
  return 0;
}

static int64_t top(const band *B) { return B->nonzero ? top_rows(B, 1) : top_rows(B, 0); }

static int64_t bottom(const band *B)
{
  return B->nonzero ? bottom_rows(B, 1) : bottom_rows(B, 0);
}

static int64_t separator(const band *B)
{
  return B->nonzero ? separator_rows(B, 1) : separator_rows(B, 0);
}

typedef struct
{
  const band *B;
  int64_t result;
} job;

static void *bottom_job(void *argument)
{
  job *j = argument;
  j->result = bottom(j->B);
  return 0;
}

/* The block rows of the BAIJ arrays (ia, ja; blocks column major), permuted by perm (row k
 * of the band the matrix's block row perm[k], its columns likewise, inv the inverse; NULL:
 * none), into the band storage F, and their LU in place, split at m (0 <= m <= n; m = n:
 * one end), the bottom on a second thread if threads > 1, its blocks' flags in nonzero
 * (n (2w + 1) of them; not read for w = 1, and may be NULL then). Returns 0, or 1 + the
 * first unknown of a row with a zero pivot or an entry that is not finite (the first found:
 * the lower of the two ends', else the separator's). */
int64_t band_factor(int64_t n, int64_t w, int64_t m, int64_t threads, const int32_t *perm,
                    const int32_t *inv, const int32_t *restrict ia, const int32_t *restrict ja,
                    const double *restrict a, double *restrict F, int32_t *restrict pivots,
                    uint8_t *restrict nonzero)
{
  const band B = {n, w, m < n ? m : n, ia, ja, a, F, pivots, perm, inv, w > 1 ? nonzero : 0};
  job lower = {&B, 0};
  pthread_t id;
  const int parallel = B.m < n && threads > 1 && pthread_create(&id, 0, bottom_job, &lower) == 0;
  int64_t upper = top(&B);
  if (parallel)
    pthread_join(id, 0);
  else
    lower.result = bottom(&B);
  if (upper || lower.result)
    return upper && (!lower.result || upper < lower.result) ? upper : lower.result;
  return separator(&B);
}

/* z -= sum_i F_ki x_i for the i of [i0, i1]. */
INLINE void subtract(const band *B, int flagged, int64_t k, int64_t i0, int64_t i1,
                     const double *restrict x, double *restrict z)
{
  for (int64_t i = i0; i <= i1; ++i)
  {
    if (!live(B, flagged, k, i))
      continue;
    const double *L = block(B, k, i);
    for (int r = 0; r < BS; ++r)
    {
      double t = 0.0;
      for (int c = 0; c < BS; ++c)
        t += L[r * BS + c] * x[i * BS + c];
      z[r] -= t;
    }
  }
}

/* x_k = D_k^-1 (x_k - sum_i F_ki x_i) for the i of [i0, i1] and [i2, i3] (the forward solve
 * of row k, x_k holding b_k). */
INLINE void forward(const band *B, int flagged, int64_t k, int64_t i0, int64_t i1, int64_t i2,
                    int64_t i3, double *restrict x)
{
  double z[BS];
  memcpy(z, x + k * BS, sizeof z);
  subtract(B, flagged, k, i0, i1, x, z);
  subtract(B, flagged, k, i2, i3, x, z);
  int piv[BS];
  for (int r = 0; r < BS; ++r)
    piv[r] = B->pivots[k * BS + r];
  getrs1(block(B, k, k), piv, z);
  memcpy(x + k * BS, z, sizeof z);
}

/* x_k -= sum_j F_kj x_j for the j of [j0, j1] (the backward solve of row k). */
INLINE void backward(const band *B, int flagged, int64_t k, int64_t j0, int64_t j1,
                     double *restrict x)
{
  for (int64_t j = j0; j <= j1; ++j)
  {
    if (!live(B, flagged, k, j))
      continue;
    const double *W = block(B, k, j);
    for (int r = 0; r < BS; ++r)
    {
      double t = 0.0;
      for (int c = 0; c < BS; ++c)
        t += W[r * BS + c] * x[j * BS + c];
      x[k * BS + r] -= t;
    }
  }
}

/* One end's half of the solve: the forward one (pass 0) or the backward one (pass 1). */
typedef struct
{
  const band *B;
  int pass;
  double *x;
} half;

INLINE void top_pass(const half *h, int flagged)
{
  const band *B = h->B;
  if (h->pass == 0)
    for (int64_t k = 0; k < B->m; ++k)
      forward(B, flagged, k, lowest(B, k), k - 1, 0, -1, h->x);
  else
    for (int64_t k = B->m - 1; k >= 0; --k)
      backward(B, flagged, k, k + 1, highest(B, k), h->x);
}

INLINE void bottom_pass(const half *h, int flagged)
{
  const band *B = h->B;
  if (h->pass == 0)
    for (int64_t k = B->n - 1; k >= B->m + B->w; --k)
      forward(B, flagged, k, k + 1, highest(B, k), 0, -1, h->x);
  else
    for (int64_t k = B->m + B->w; k < B->n; ++k)
      backward(B, flagged, k, lowest(B, k), k - 1, h->x);
}

/* One end's half of a pass (the bottom's or the top's), with the flags or without. */
INLINE void end_pass(const half *h, int bottom)
{
  if (h->B->nonzero)
    bottom ? bottom_pass(h, 1) : top_pass(h, 1);
  else
    bottom ? bottom_pass(h, 0) : top_pass(h, 0);
}

static void *top_half(void *argument)
{
  end_pass(argument, 0);
  return 0;
}

static void *bottom_half(void *argument)
{
  end_pass(argument, 1);
  return 0;
}

/* Both ends' halves of a pass, the bottom on a second thread if there is one to make. */
static void ends(const band *B, int pass, int64_t threads, double *x)
{
  half h = {B, pass, x};
  pthread_t id;
  const int parallel = B->m < B->n && threads > 1 && pthread_create(&id, 0, bottom_half, &h) == 0;
  top_half(&h);
  if (parallel)
    pthread_join(id, 0);
  else
    bottom_half(&h);
}

/* The separator's rows of both passes, between the ends' (s: the row after them). */
INLINE void middle(const band *B, int flagged, int64_t s, double *restrict y)
{
  for (int64_t k = B->m; k < s; ++k) /* the top's and the separator's terms, the bottom's */
    forward(B, flagged, k, lowest(B, k), k - 1, s, highest(B, k), y);
  for (int64_t k = s - 1; k >= B->m; --k)
    backward(B, flagged, k, k + 1, s - 1, y);
}

/* x = A^-1 b from the LU of band_factor (the same n, w, m, perm, and its nonzero flags);
 * with a perm, in work (n BS values) first. */
void band_solve(int64_t n, int64_t w, int64_t m, int64_t threads, const int32_t *perm,
                const double *restrict F, const int32_t *restrict pivots,
                const uint8_t *restrict nonzero, const double *restrict b, double *restrict x,
                double *restrict work)
{
  const band B = {n, w, m < n ? m : n, 0, 0, 0, (double *)F, (int32_t *)pivots, perm, 0,
                  w > 1 ? (uint8_t *)nonzero : 0};
  const int64_t s = B.m + w < n ? B.m + w : n;
  double *y = perm ? work : x;
  if (perm)
    for (int64_t k = 0; k < n; ++k)
      memcpy(y + k * BS, b + (int64_t)perm[k] * BS, BS * sizeof(double));
  else
    memcpy(y, b, (size_t)(n * BS) * sizeof(double));
  ends(&B, 0, threads, y);
  if (B.nonzero)
    middle(&B, 1, s, y);
  else
    middle(&B, 0, s, y);
  ends(&B, 1, threads, y);
  if (perm)
    for (int64_t k = 0; k < n; ++k)
      memcpy(x + (int64_t)perm[k] * BS, y + k * BS, BS * sizeof(double));
}
