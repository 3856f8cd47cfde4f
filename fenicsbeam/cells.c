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
 * An integral of many entities is shared between threads (POSIX threads, made at each
 * call): each takes a contiguous range of its entities and adds to the blocks that no other
 * range touches, in the order of its range; the blocks that two ranges touch ("shared")
 * are added to afterwards on one thread, by the entities that touch them, in their order.
 * Every block thus receives its contributions in the order of one thread's loop, and the
 * result is the same to the last bit whatever the number of threads.
 *
 * Plain C17 and POSIX threads, no Python or PETSc headers: loaded with ctypes.
 */
#include <pthread.h>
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
  /* scratch, one entity's, for each thread: thread t's at w + t w_size, ... */
  double *w, *coordinates, *element;
  int64_t w_size, coordinates_size, element_size;
} fb_form;

/* One thread's scratch. */
typedef struct
{
  double *w, *coordinates, *element;
} fb_scratch;

static fb_scratch scratch(const fb_form *f, int32_t t)
{
  return (fb_scratch){f->w + t * f->w_size, f->coordinates + t * f->coordinates_size,
                      f->element + t * f->element_size};
}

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
static void gather(const fb_form *f, const fb_scratch *s, const int8_t *restrict active,
                   int32_t cell)
{
  double *restrict w = s->w;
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
      s->coordinates[3 * i + d] = f->x[3 * (int64_t)nodes[i] + d];
}

/* One integral: its kernel, the coefficients it reads, its n entities (stride 1: cells; 2:
 * (cell, local facet) pairs) and, for a matrix, where the block of dofs i, j of entity e lies
 * in the BAIJ values, at[(e nd + i) nd + j], and whether it is the block's first
 * contribution. Shared between ``threads`` threads (1: none), with, for each entity's
 * vector blocks (e nd + i) and matrix blocks ((e nd + i) nd + j), whether another thread's
 * range touches it too, and the entities that touch such blocks (cells.py's _Integral
 * mirrors it). */
typedef struct
{
  fb_kernel kernel;
  const int8_t *active;
  int64_t n;
  const int32_t *entities;
  int32_t stride;
  const int64_t *at;
  const uint8_t *first;
  int32_t threads;
  const uint8_t *vector_shared, *matrix_shared;
  int64_t num_boundary;
  const int64_t *boundary;
} fb_integral;

/* The element tensor of entity e into s's scratch, zeroed first (FFCx's kernels add to it);
 * returns its cell. */
static int32_t tabulate(const fb_form *f, const fb_scratch *s, const fb_integral *g, int64_t e,
                        int64_t size)
{
  static const uint8_t no_permutation = 0;
  const int32_t cell = g->entities[g->stride * e];
  gather(f, s, g->active, cell);
  memset(s->element, 0, (size_t)size * sizeof(double));
  g->kernel(s->element, s->w, f->constants, s->coordinates,
            g->stride == 2 ? g->entities + 2 * e + 1 : 0, &no_permutation, 0);
  return cell;
}

/* Which blocks of an entity a loop adds: all of them (one thread), those no other thread
 * touches (a thread's range), those another thread touches too (the pass after). */
enum part
{
  ALL,
  OWN,
  SHARED
};

static int takes(enum part part, const uint8_t *shared, int64_t k)
{
  return part == ALL || (part == SHARED) == (shared[k] != 0);
}

/* Entity e's vector blocks of ``part``, added to b. */
static void vector_entity(const fb_form *f, const fb_scratch *s, const fb_integral *g,
                          int64_t e, enum part part, double *restrict b)
{
  const int32_t nd = f->num_arguments;
  const int32_t cell = tabulate(f, s, g, e, nd * BS);
  const int32_t *restrict dofs = f->arguments + (int64_t)cell * nd;
  const double *restrict be = s->element;
  for (int32_t i = 0; i < nd; ++i)
    if (takes(part, g->vector_shared, e * nd + i))
      for (int32_t r = 0; r < BS; ++r)
        b[(int64_t)dofs[i] * BS + r] += be[i * BS + r];
}

/* Entity e's matrix blocks of ``part``, each written into the BAIJ values a at its first
 * contribution and added to at the others. Rows and columns of the dofs bc marks (NULL:
 * none) are left out (DOLFINx's assembly with conditions). */
static void matrix_entity(const fb_form *f, const fb_scratch *s, const fb_integral *g,
                          int64_t e, enum part part, const int8_t *restrict bc,
                          double *restrict a)
{
  const int32_t nd = f->num_arguments, m = nd * BS;
  double *restrict E = s->element;
  const int32_t cell = tabulate(f, s, g, e, (int64_t)m * m);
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
      if (!takes(part, g->matrix_shared, k))
        continue;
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

/* One thread's range of an integral's entities, into a vector (bc unused) or a matrix. */
typedef struct
{
  const fb_form *f;
  const fb_integral *g;
  int32_t thread, is_matrix;
  int64_t lo, hi;
  enum part part;
  const int8_t *bc;
  double *out;
} fb_range;

static void *run(void *argument)
{
  const fb_range *r = argument;
  const fb_scratch s = scratch(r->f, r->thread);
  for (int64_t e = r->lo; e < r->hi; ++e)
    if (r->is_matrix)
      matrix_entity(r->f, &s, r->g, e, r->part, r->bc, r->out);
    else
      vector_entity(r->f, &s, r->g, e, r->part, r->out);
  return 0;
}

/* The most threads an integral is shared between. */
#define MAX_THREADS 64

/* One integral into out: on its threads, entity t n / T to (t + 1) n / T on thread t, then
 * its shared blocks on this one. A thread that cannot be made leaves its range to this one. */
static void integral(const fb_form *f, const fb_integral *g, int32_t is_matrix,
                     const int8_t *bc, double *out)
{
  const int32_t T = g->threads < 1 ? 1 : g->threads > MAX_THREADS ? MAX_THREADS : g->threads;
  fb_range ranges[MAX_THREADS];
  pthread_t ids[MAX_THREADS];
  int made[MAX_THREADS] = {0};
  for (int32_t t = 0; t < T; ++t)
    ranges[t] = (fb_range){f, g, t, is_matrix, g->n * t / T, g->n * (t + 1) / T,
                           T == 1 ? ALL : OWN, bc, out};
  for (int32_t t = 1; t < T; ++t)
    made[t] = pthread_create(&ids[t], 0, run, &ranges[t]) == 0;
  run(&ranges[0]);
  for (int32_t t = 1; t < T; ++t)
    if (made[t])
      pthread_join(ids[t], 0);
    else
      run(&ranges[t]);
  if (T == 1)
    return;
  const fb_scratch s = scratch(f, 0);
  for (int64_t k = 0; k < g->num_boundary; ++k)
    if (is_matrix)
      matrix_entity(f, &s, g, g->boundary[k], SHARED, bc, out);
    else
      vector_entity(f, &s, g, g->boundary[k], SHARED, out);
}

/* b = the vector of the count integrals (b: size values, zeroed first). */
void fb_vector(const fb_form *f, int32_t count, const fb_integral *integrals, int64_t size,
               double *restrict b)
{
  memset(b, 0, (size_t)size * sizeof(double));
  for (const fb_integral *g = integrals; g < integrals + count; ++g)
    integral(f, g, 0, 0, b);
}

/* The BAIJ values a = the matrix of the count integrals, rows and columns of the dofs bc
 * marks left out: the nz blocks at zero (blocks of the pattern no integral writes) zeroed,
 * the n entries at diagonal (the conditions') 1. */
void fb_matrix(const fb_form *f, int32_t count, const fb_integral *integrals,
               const int8_t *restrict bc, int64_t nz, const int64_t *restrict zero, int64_t n,
               const int64_t *restrict diagonal, double *restrict a)
{
  for (const fb_integral *g = integrals; g < integrals + count; ++g)
    integral(f, g, 1, bc, a);
  for (int64_t k = 0; k < nz; ++k)
    memset(a + zero[k], 0, BS * BS * sizeof(double));
  for (int64_t k = 0; k < n; ++k)
    a[diagonal[k]] = 1.0;
}
