/* Calls one CasADi-generated C function of a compiled library on rows of inputs, for callgrind.
 *
 *   ab_driver LIBRARY FUNCTION INPUTS.bin CALLS
 *
 * INPUTS.bin holds rows of doubles, each row the function's dense inputs one after the other.
 * Call i takes row i modulo the number of rows.  Used by `stepmap bench --ab --callgrind`
 * (stepmap/tools/ab.py): valgrind counts the instructions inside FUNCTION only, and a C process
 * starts in milliseconds under valgrind where Python takes minutes.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef long long int casadi_int;
typedef int (*eval_t)(const double **, double **, casadi_int *, double *, int);
typedef casadi_int (*count_t)(void);
typedef const casadi_int *(*sparsity_t)(casadi_int);
typedef int (*work_t)(casadi_int *, casadi_int *, casadi_int *, casadi_int *);

static void *symbol(void *lib, const char *function, const char *suffix) {
  char name[512];
  snprintf(name, sizeof name, "%s%s", function, suffix);
  void *s = dlsym(lib, name);
  if (!s) { fprintf(stderr, "ab_driver: no symbol %s\n", name); exit(2); }
  return s;
}

static casadi_int numel(const casadi_int *sp) {
  casadi_int nrow = sp[0], ncol = sp[1];
  if (sp[2] == 1) return nrow * ncol;   /* compact dense: {nrow, ncol, 1} */
  return sp[2 + ncol];                  /* colind[ncol]: the number of nonzeros */
}

int main(int argc, char **argv) {
  if (argc != 5) { fprintf(stderr, "usage: ab_driver LIBRARY FUNCTION INPUTS.bin CALLS\n"); return 2; }
  void *lib = dlopen(argv[1], RTLD_NOW);
  if (!lib) { fprintf(stderr, "ab_driver: %s\n", dlerror()); return 2; }
  const char *fn = argv[2];
  eval_t eval = (eval_t)symbol(lib, fn, "");
  casadi_int n_in = ((count_t)symbol(lib, fn, "_n_in"))(), n_out = ((count_t)symbol(lib, fn, "_n_out"))();
  sparsity_t sp_in = (sparsity_t)symbol(lib, fn, "_sparsity_in"), sp_out = (sparsity_t)symbol(lib, fn, "_sparsity_out");
  casadi_int sz_arg, sz_res, sz_iw, sz_w, row = 0;
  ((work_t)symbol(lib, fn, "_work"))(&sz_arg, &sz_res, &sz_iw, &sz_w);
  const double **arg = calloc(sz_arg + 1, sizeof *arg);
  double **res = calloc(sz_res + 1, sizeof *res);
  casadi_int *iw = calloc(sz_iw + 1, sizeof *iw);
  double *w = calloc(sz_w + 1, sizeof *w);
  for (casadi_int i = 0; i < n_in; i++) row += numel(sp_in(i));
  for (casadi_int i = 0; i < n_out; i++) res[i] = calloc(numel(sp_out(i)) + 1, sizeof(double));
  FILE *f = fopen(argv[3], "rb");
  if (!f) { perror(argv[3]); return 2; }
  fseek(f, 0, SEEK_END);
  long rows = ftell(f) / (long)(row * sizeof(double));
  rewind(f);
  double *data = malloc(rows * row * sizeof(double));
  if (rows < 1 || fread(data, sizeof(double), rows * row, f) != (size_t)(rows * row)) {
    fprintf(stderr, "ab_driver: %s holds no whole row of %lld doubles\n", argv[3], row);
    return 2;
  }
  fclose(f);
  long calls = atol(argv[4]);
  for (long k = 0; k < calls; k++) {
    const double *x = data + (k % rows) * row;
    for (casadi_int i = 0; i < n_in; i++) { arg[i] = x; x += numel(sp_in(i)); }
    if (eval(arg, res, iw, w, 0)) { fprintf(stderr, "ab_driver: %s failed on call %ld\n", fn, k); return 1; }
  }
  return 0;
}
