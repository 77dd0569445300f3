
/* u^in (91) and the closest pair over neighbour lists (NSLOT > 0) or all pairs (NSLOT == 0), as
   one CasADi external Function (workbench.codegen.pairs):

     pairs(x[NDIM x NAG], params[NPAR], lists[NAG*NSLOT]) -> (u_in[NDIM x NAG], closest[3])

   Agent i's sum runs over its slots WB_W at a time: the neighbours' positions are gathered into
   lanes and the pair law wb_law (the family's g of (92) with the mask of
   workbench.models.interaction.pair_law, generated from its SX Function) acts on all lanes at
   once.  A list's unused slots hold i itself and sit at its end: the loop stops before them, and
   the lanes past the end hold i too (distance zero: the law gives 0 and the closest pair skips
   them).  The closest pair is [d_min, i, j] with i < j (0-based) of the scan over agents, then
   slots (strict <: the first on ties), as workbench.simulation.separation's MX forms: each
   agent's least squared distance is a running minimum over its lanes, and the first agent with
   the least of them is scanned once more, in slot order, for its first slot at that distance.
   It is computed only where asked for (res[1] not NULL: RK4's later stages ask for u^in only). */
typedef double casadi_real;
typedef long long int casadi_int;

static const casadi_int wb_sp_x[3] = {NDIM, NAG, 1};
static const casadi_int wb_sp_p[3] = {NPAR, 1, 1};
static const casadi_int wb_sp_l[3] = {NAG * NSLOT, 1, 1};
static const casadi_int wb_sp_c[3] = {3, 1, 1};

#if NSLOT > 0
#define SLOT_AGENT(s) nb[s]
#else
#define SLOT_AGENT(s) (s)
#endif

/* W doubles at base[m[l]]: the target's gather instruction where it has one (the same loads) */
#if WB_W == 8 && defined(__AVX512F__)
#include <immintrin.h>
static inline wb_v wb_gather(const double* base, wb_m m) { return (wb_v)_mm512_i64gather_pd((__m512i)m, base, 8); }
#elif WB_W == 4 && defined(__AVX2__)
#include <immintrin.h>
static inline wb_v wb_gather(const double* base, wb_m m) { return (wb_v)_mm256_i64gather_pd(base, (__m256i)m, 8); }
#else
static inline wb_v wb_gather(const double* base, wb_m m) { wb_v r; for (int l = 0; l < WB_W; ++l) r[l] = base[m[l]]; return r; }
#endif

/* agent i's used slots: its list's unused slots hold i and sit at its end (a binary search) */
static inline casadi_int slot_count(const double* nb, casadi_int i) {
  casadi_int lo = 0, hi = NSLOT;
  while (lo < hi) { casadi_int mid = (lo + hi) / 2; if (nb[mid] == (double)i) hi = mid; else lo = mid + 1; }
  return lo;
}

int pairs(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  const double* x = arg[0];
  const double* lists = arg[2];
  double* xt = w;  /* positions by coordinate: xt[a*NAG + j] */
  wb_v par[NPAR > 0 ? NPAR : 1];
  double g_best = INFINITY;
  casadi_int g_i = 0;
  wb_v lane;
  const int closest = res[1] != 0;  /* RK4's later stages ask for u^in only */
  (void)iw; (void)mem;
  for (int l = 0; l < WB_W; ++l) lane[l] = (double)l;
  for (casadi_int j = 0; j < NAG; ++j)
    for (int a = 0; a < NDIM; ++a) xt[a * NAG + j] = x ? x[a + NDIM * j] : 0.0;
  for (int k = 0; k < NPAR; ++k) par[k] = wb_splat(arg[1] ? arg[1][k] : 0.0);
  for (casadi_int i = 0; i < NAG; ++i) {
    wb_v xi[NDIM], acc[NDIM];
    wb_v best = wb_splat(INFINITY), me = wb_splat((double)i);
    casadi_int count = NSLOT > 0 ? NSLOT : NAG;
#if NSLOT > 0
    const double* nb = lists + i * NSLOT;
    count = slot_count(nb, i);
#endif
    for (int a = 0; a < NDIM; ++a) { xi[a] = wb_splat(xt[a * NAG + i]); acc[a] = wb_splat(0.0); }
    for (casadi_int s0 = 0; s0 < (count > 0 ? count : 1); s0 += WB_W) {  /* an empty list: one chunk of
                                                                          itself (NaN if x_i is, as in MX) */
      wb_v d[NDIM], jv, slot = wb_splat((double)s0) + lane, r2, f;
      if (s0 + WB_W <= (NSLOT > 0 ? NSLOT : count)) {  /* a whole chunk: no bounds to check */
#if NSLOT > 0
        wb_m jm;  /* slots past count hold i (see above) */
        memcpy(&jv, nb + s0, sizeof(wb_v));
        jm = __builtin_convertvector(jv, wb_m);
        for (int a = 0; a < NDIM; ++a) d[a] = wb_gather(xt + a * NAG, jm);
#else
        jv = slot;  /* all pairs: slot s is agent s, contiguous */
        for (int a = 0; a < NDIM; ++a) memcpy(&d[a], xt + a * NAG + s0, sizeof(wb_v));
#endif
      } else {  /* the last, partial chunk */
        for (int l = 0; l < WB_W; ++l) {
          casadi_int s = s0 + l;
          casadi_int j = s < count ? (casadi_int)SLOT_AGENT(s) : i;
          jv[l] = (double)j;
          for (int a = 0; a < NDIM; ++a) d[a][l] = xt[a * NAG + j];
        }
      }
      for (int a = 0; a < NDIM; ++a) d[a] = xi[a] - d[a];
      r2 = d[0] * d[0];  /* d0^2 + d1^2 + ...: the order of the SX sum */
      for (int a = 1; a < NDIM; ++a) r2 = r2 + d[a] * d[a];
      {
        const wb_v* law_arg[2] = {&r2, par};
        wb_v* law_res[1] = {&f};
        wb_law(law_arg, law_res);
      }
      for (int a = 0; a < NDIM; ++a) acc[a] += d[a] * f;
      if (closest) best = wb_fmin(best, wb_sel(jv == me, wb_splat(INFINITY), r2));
    }
    if (closest) {
      double b = best[0];
      for (int l = 1; l < WB_W; ++l) b = best[l] < b ? best[l] : b;
      if (b < g_best) { g_best = b; g_i = i; }
    }
    if (res[0]) {
      for (int a = 0; a < NDIM; ++a) {
        double sum = acc[a][0];
        for (int l = 1; l < WB_W; ++l) sum += acc[a][l];
        res[0][a + NDIM * i] = -sum;
      }
    }
  }
  if (res[1]) {  /* the closest agent's first slot at that distance (the same arithmetic, in order) */
    casadi_int g_slot = 0, count = NSLOT > 0 ? slot_count(lists + g_i * NSLOT, g_i) : NAG;
    for (casadi_int s = 0; s < count; ++s) {
      casadi_int j = NSLOT > 0 ? (casadi_int)lists[g_i * NSLOT + s] : s;
      double r2 = 0;
      if (j == g_i) continue;
      for (int a = 0; a < NDIM; ++a) {
        double d = xt[a * NAG + g_i] - xt[a * NAG + j];
        r2 = a == 0 ? d * d : r2 + d * d;
      }
      if (r2 == g_best) { g_slot = s; break; }
    }
    casadi_int g_j = NSLOT > 0 ? (NAG > 0 ? (casadi_int)lists[g_i * NSLOT + g_slot] : 0) : g_slot;
    res[1][0] = sqrt(g_best);
    res[1][1] = (double)(g_i < g_j ? g_i : g_j);
    res[1][2] = (double)(g_i < g_j ? g_j : g_i);
  }
  return 0;
}

int pairs_checkout(void) { return 0; }
void pairs_release(int mem) { (void)mem; }
void pairs_incref(void) {}
void pairs_decref(void) {}
casadi_int pairs_n_in(void) { return 3; }
casadi_int pairs_n_out(void) { return 2; }
const char* pairs_name_in(casadi_int i) { return i == 0 ? "x" : i == 1 ? "p_int" : i == 2 ? "neighbours" : 0; }
const char* pairs_name_out(casadi_int i) { return i == 0 ? "u_in" : i == 1 ? "closest" : 0; }
const casadi_int* pairs_sparsity_in(casadi_int i) { return i == 0 ? wb_sp_x : i == 1 ? wb_sp_p : i == 2 ? wb_sp_l : 0; }
const casadi_int* pairs_sparsity_out(casadi_int i) { return i == 0 ? wb_sp_x : i == 1 ? wb_sp_c : 0; }
int pairs_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w) {
  if (sz_arg) *sz_arg = 3;
  if (sz_res) *sz_res = 2;
  if (sz_iw) *sz_iw = 0;
  if (sz_w) *sz_w = NDIM * NAG;
  return 0;
}
