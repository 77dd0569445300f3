
#include <math.h>
#include <string.h>
typedef double wb_v __attribute__((vector_size(8 * WB_W)));
typedef long long wb_m __attribute__((vector_size(8 * WB_W)));
static inline wb_v wb_splat(double x) { wb_v r; for (int i = 0; i < WB_W; ++i) r[i] = x; return r; }
static inline wb_v wb_b(wb_m m) { return __builtin_convertvector(-m, wb_v); }  /* -1/0 -> 1.0/0.0 */
static inline wb_v wb_sel(wb_m m, wb_v a, wb_v b) { return (wb_v)((m & (wb_m)a) | (~m & (wb_m)b)); }
static inline wb_v wb_sqrt(wb_v a) { wb_v r; for (int i = 0; i < WB_W; ++i) r[i] = __builtin_sqrt(a[i]); return r; }
static inline wb_v wb_fabs(wb_v a) { wb_v r; for (int i = 0; i < WB_W; ++i) r[i] = __builtin_fabs(a[i]); return r; }
/* glibc's fmax/fmin: x when x >= y (x <= y) or y is NaN, else y (the scalar code's are
   compile.INLINE_MINMAX, the same rule) */
static inline wb_v wb_fmax(wb_v a, wb_v b) { return wb_sel((a >= b) | (b != b), a, b); }
static inline wb_v wb_fmin(wb_v a, wb_v b) { return wb_sel((a <= b) | (b != b), a, b); }
static inline double wb_sign1(double x) { return x < 0 ? -1 : x > 0 ? 1 : x; }
#define WB_LANE1(f, a) ({ wb_v r_; for (int i_ = 0; i_ < WB_W; ++i_) r_[i_] = f((a)[i_]); r_; })
#define WB_LANE2(f, a, b) ({ wb_v r_; for (int i_ = 0; i_ < WB_W; ++i_) r_[i_] = f((a)[i_], (b)[i_]); r_; })
