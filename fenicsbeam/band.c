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
 * Plain C17, no Python or PETSc headers: loaded with ctypes.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#ifndef BLOCK_SIZE
#error "compile with -DBLOCK_SIZE=bs (1 to 8)"
#endif
#define BS BLOCK_SIZE

/* LU of D in place (rows swapped by piv; U's diagonal as reciprocals): 0, or 1 + the column
 * of a zero pivot. */
static int getrf(double *restrict D, int *restrict piv)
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
static void getrs(const double *restrict D, const int *restrict piv, double *restrict B)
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
static void getrs1(const double *restrict D, const int *restrict piv, double *restrict b)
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

/* The band of block rows of the BAIJ arrays (ia, ja; blocks column major), then its LU,
 * row by row (the rows above row k are finished when it is reduced).
 * Returns 0, or 1 + the row of a zero pivot (or the first row of a block row with an entry
 * that is not finite). */
int64_t band_factor(int64_t n, int64_t w, const int32_t *restrict ia, const int32_t *restrict ja,
                    const double *restrict a, double *restrict F, int32_t *restrict pivots)
{
  const int64_t width = 2 * w + 1, b2 = BS * BS;
  for (int64_t k = 0; k < n; ++k)
  {
    double *row = F + k * width * b2;
    double finite[BS] = {0.0}; /* sums of 0 v: 0, or NaN for an infinite or NaN entry */
    int64_t next = k - w; /* the first block of the row not yet written */
    for (int32_t e = ia[k]; e < ia[k + 1]; ++e)
    {
      if (ja[e] > next)
        memset(row + (next - k + w) * b2, 0, (size_t)((ja[e] - next) * b2) * sizeof(double));
      next = ja[e] + 1;
      double *restrict blk = row + (ja[e] - k + w) * b2;
      const double *restrict src = a + (int64_t)e * b2;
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
        return k * BS + 1;
    /* F_kj -= F_ki W_ij for the rows i above, W_ij = D_i^-1 A_ij their upper blocks */
    for (int64_t i = (k > w ? k - w : 0); i < k; ++i)
    {
      const double *L = row + (i - k + w) * b2;
      const double *upper = F + i * width * b2;
      int64_t last = (i + w < n - 1 ? i + w : n - 1);
      for (int64_t j = i + 1; j <= last; ++j)
      {
        const double *W = upper + (j - i + w) * b2;
        double *C = row + (j - k + w) * b2;
        for (int r = 0; r < BS; ++r)
          for (int m = 0; m < BS; ++m)
          {
            double f = L[r * BS + m];
            for (int c = 0; c < BS; ++c)
              C[r * BS + c] -= f * W[m * BS + c];
          }
      }
    }
    double *D = row + w * b2;
    int piv[BS];
    int zero = getrf(D, piv);
    if (zero)
      return k * BS + zero;
    for (int r = 0; r < BS; ++r)
      pivots[k * BS + r] = piv[r];
    int64_t last = (k + w < n - 1 ? k + w : n - 1);
    for (int64_t j = k + 1; j <= last; ++j)
      getrs(D, piv, row + (j - k + w) * b2);
  }
  return 0;
}

/* x = A^-1 b from the LU of band_factor. */
void band_solve(int64_t n, int64_t w, const double *restrict F, const int32_t *restrict pivots,
                const double *restrict b, double *restrict x)
{
  const int64_t width = 2 * w + 1, b2 = BS * BS;
  for (int64_t k = 0; k < n; ++k)
  {
    const double *row = F + k * width * b2;
    double z[BS];
    memcpy(z, b + k * BS, sizeof z);
    for (int64_t i = (k > w ? k - w : 0); i < k; ++i)
    {
      const double *L = row + (i - k + w) * b2;
      for (int r = 0; r < BS; ++r)
      {
        double s = 0.0;
        for (int c = 0; c < BS; ++c)
          s += L[r * BS + c] * x[i * BS + c];
        z[r] -= s;
      }
    }
    int piv[BS];
    for (int r = 0; r < BS; ++r)
      piv[r] = pivots[k * BS + r];
    getrs1(row + w * b2, piv, z);
    memcpy(x + k * BS, z, sizeof z);
  }
  for (int64_t k = n - 1; k >= 0; --k)
  {
    const double *row = F + k * width * b2;
    int64_t last = (k + w < n - 1 ? k + w : n - 1);
    for (int64_t j = k + 1; j <= last; ++j)
    {
      const double *W = row + (j - k + w) * b2;
      for (int r = 0; r < BS; ++r)
      {
        double s = 0.0;
        for (int c = 0; c < BS; ++c)
          s += W[r * BS + c] * x[j * BS + c];
        x[k * BS + r] -= s;
      }
    }
  }
}
