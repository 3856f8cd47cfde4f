/* DOLFINx's assembly of a form's cell and exterior facet integrals, one C loop per integral
 * (fenicsbeam/cells.py): for each entity, its coefficients gathered from the functions'
 * arrays, its cell's coordinates, the FFCx kernel, and its element tensor added to the
 * vector, or written into the blocks of a serial BAIJ matrix at offsets found once.
 *
 * The coefficients are packed as DOLFINx packs them (every coefficient of the form, in the
 * form's order, each its cell's dofs times its block size, dof by dof), for spaces whose
 * elements need no dof transformations; the coordinates as DOLFINx passes them (3 per
 * geometry node). BAIJ blocks are column major.
 *
 * The arguments' block size is a compile-time constant, BLOCK_SIZE (the loops over a block
 * unroll): a library per block size.
 *
 * Plain C17, no Python or PETSc headers: loaded with ctypes.
 */
#include <stdint.h>
#include <string.h>

#ifndef BLOCK_SIZE
#error "compile with -DBLOCK_SIZE=bs"
#endif
#define BS BLOCK_SIZE

typedef void (*fb_kernel)(double *restrict A, const double *restrict w,
                          const double *restrict c, const double *restrict x,
                          const int *restrict entity, const uint8_t *restrict perm, void *data);

/* What the integrals of one form share (cells.py's _Form mirrors it). */
typedef struct
{
  int32_t num_coefficients;
  const double *const *values;   /* each coefficient's array */
  const int32_t *const *dofs;    /* each coefficient's dofs of the cells, cell by cell */
  const int32_t *num_dofs;       /* each coefficient's dofs per cell */
  const int32_t *bs;             /* each coefficient's block size */
  const double *constants;
  const double *x;               /* the mesh's geometry, 3 per node */
  const int32_t *x_dofs;         /* its nodes of the cells */
  int32_t x_num_dofs;
  const int32_t *arguments;      /* the arguments' (blocked, BS) dofs of the cells */
  int32_t num_arguments;
  double *w, *coordinates, *element; /* scratch: one entity's */
} fb_form;

/* w[i bs + b] = v[dofs[i] bs + b] for the n dofs, the block size a constant where it is one
 * of the usual ones (the copies unroll). */
#define COPY(BSV)                                                                            \
  for (int32_t i = 0; i < n; ++i)                                                            \
    for (int32_t b = 0; b < (BSV); ++b)                                                      \
      w[i * (BSV) + b] = v[(int64_t)dofs[i] * (BSV) + b];

static void copy(double *restrict w, const double *restrict v, const int32_t *restrict dofs,
                 int32_t n, int32_t bs)
{
  switch (bs)
  {
  case 1:
    COPY(1) break;
  case 3:
    COPY(3) break;
  case 4:
    COPY(4) break;
  case 8:
    COPY(8) break;
  default:
    COPY(bs)
  }
}

/* The coefficients (those ``active`` marks) and coordinates of ``cell``, into the scratch. */
static void gather(const fb_form *f, const int8_t *restrict active, int32_t cell)
{
  double *restrict w = f->w;
  for (int32_t k = 0; k < f->num_coefficients; ++k)
  {
    const int32_t n = f->num_dofs[k], bs = f->bs[k];
    if (active[k])
      copy(w, f->values[k], f->dofs[k] + (int64_t)cell * n, n, bs);
    w += n * bs;
  }
  const int32_t *restrict nodes = f->x_dofs + (int64_t)cell * f->x_num_dofs;
  for (int32_t i = 0; i < f->x_num_dofs; ++i)
    for (int d = 0; d < 3; ++d)
      f->coordinates[3 * i + d] = f->x[3 * (int64_t)nodes[i] + d];
}

/* The element tensor of entity e (stride 1: cells; 2: (cell, local facet) pairs), zeroed
 * first (FFCx's kernels add to it); returns its cell. */
static int32_t tabulate(const fb_form *f, fb_kernel kernel, const int8_t *active,
                        const int32_t *entities, int32_t stride, int64_t e, int64_t size)
{
  static const uint8_t no_permutation = 0;
  const int32_t cell = entities[stride * e];
  gather(f, active, cell);
  memset(f->element, 0, (size_t)size * sizeof(double));
  kernel(f->element, f->w, f->constants, f->coordinates, stride == 2 ? entities + 2 * e + 1 : 0,
         &no_permutation, 0);
  return cell;
}

/* One integral: its kernel, the coefficients it reads, its n entities (stride 1: cells; 2:
 * (cell, local facet) pairs) and, for a matrix, where the block of dofs i, j of entity e lies
 * in the BAIJ values, at[(e nd + i) nd + j], and whether it is the block's first
 * contribution (cells.py's _Integral mirrors it). */
typedef struct
{
  fb_kernel kernel;
  const int8_t *active;
  int64_t n;
  const int32_t *entities;
  int32_t stride;
  const int64_t *at;
  const uint8_t *first;
} fb_integral;

/* b = the vector of the count integrals (b: size values, zeroed first). */
void fb_vector(const fb_form *f, int32_t count, const fb_integral *integrals, int64_t size,
               double *restrict b)
{
  const int32_t nd = f->num_arguments;
  memset(b, 0, (size_t)size * sizeof(double));
  for (const fb_integral *g = integrals; g < integrals + count; ++g)
    for (int64_t e = 0; e < g->n; ++e)
    {
      const int32_t cell = tabulate(f, g->kernel, g->active, g->entities, g->stride, e, nd * BS);
      const int32_t *restrict dofs = f->arguments + (int64_t)cell * nd;
      const double *restrict be = f->element;
      for (int32_t i = 0; i < nd; ++i)
        for (int32_t r = 0; r < BS; ++r)
          b[(int64_t)dofs[i] * BS + r] += be[i * BS + r];
    }
}

/* The matrix of one integral into the BAIJ values a, each block written at its first
 * contribution and added to at the others. Rows and columns of the dofs bc marks (NULL:
 * none) are left out (DOLFINx's assembly with conditions). */
static void matrix(const fb_form *f, const fb_integral *g, const int8_t *restrict bc,
                   double *restrict a)
{
  const int32_t nd = f->num_arguments, m = nd * BS;
  double *restrict E = f->element;
  for (int64_t e = 0; e < g->n; ++e)
  {
    const int32_t cell = tabulate(f, g->kernel, g->active, g->entities, g->stride, e,
                                  (int64_t)m * m);
    const int32_t *restrict dofs = f->arguments + (int64_t)cell * nd;
    if (bc)
      for (int32_t i = 0; i < nd; ++i)
        for (int32_t r = 0; r < BS; ++r)
          if (bc[(int64_t)dofs[i] * BS + r])
            for (int32_t k = 0; k < m; ++k)
            {
              E[(i * BS + r) * m + k] = 0.0;
              E[k * m + i * BS + r] = 0.0;
            }
    for (int32_t i = 0; i < nd; ++i)
      for (int32_t j = 0; j < nd; ++j)
      {
        const int64_t k = (e * nd + i) * nd + j;
        double *restrict block = a + g->at[k];
        const double *restrict rows = E + i * BS * m + j * BS;
        if (g->first[k])
          for (int32_t c = 0; c < BS; ++c)
            for (int32_t r = 0; r < BS; ++r)
              block[c * BS + r] = rows[r * m + c];
        else
          for (int32_t c = 0; c < BS; ++c)
            for (int32_t r = 0; r < BS; ++r)
              block[c * BS + r] += rows[r * m + c];
      }
  }
}

/* The BAIJ values a = the matrix of the count integrals: the nz blocks at zero (blocks of
 * the pattern no integral writes) zeroed, the n entries at diagonal (the conditions') 1. */
void fb_matrix(const fb_form *f, int32_t count, const fb_integral *integrals,
               const int8_t *restrict bc, int64_t nz, const int64_t *restrict zero, int64_t n,
               const int64_t *restrict diagonal, double *restrict a)
{
  for (const fb_integral *g = integrals; g < integrals + count; ++g)
    matrix(f, g, bc, a);
  for (int64_t k = 0; k < nz; ++k)
    memset(a + zero[k], 0, BS * BS * sizeof(double));
  for (int64_t k = 0; k < n; ++k)
    a[diagonal[k]] = 1.0;
}
