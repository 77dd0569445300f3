
/* member l of group g (padding lanes repeat the last member) */
static inline void wb_gather(wb_v* dst, const double* src, int n, int b, int g) {
  for (int i = 0; i < n; ++i) for (int l = 0; l < WB_W; ++l) dst[i][l] = src[(g + l < b ? g + l : b - 1) * n + i];
}
/* one step's outputs: the log of every step, u at a row's first step */
static inline void wb_put_step(const wb_v* lv, const wb_v* uv, int r, int e, int b, int g, double* logs, double* u_rows) {
  for (int l = 0; l < WB_W && g + l < b; ++l) {
    double* lg = logs + (((size_t)r * b + g + l) * E + e) * NLOG;
    for (int i = 0; i < NLOG; ++i) lg[i] = lv[i][l];
    if (e == 0) for (int i = 0; i < NN; ++i) u_rows[((size_t)r * b + g + l) * NN + i] = uv[i][l];
  }
}
static inline void wb_put_row(const wb_v* st, int r, int b, int g, double* S_rows) {
  for (int l = 0; l < WB_W && g + l < b; ++l)
    for (int i = 0; i < NS; ++i) S_rows[((size_t)r * b + g + l) * NS + i] = st[i][l];
}
