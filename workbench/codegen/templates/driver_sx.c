
/* the whole step is one vectorised Function: (state, t, p, bounds) -> (state+, u, log) */
int wb_chunk(int b, int R, const double* S0, const double* ts, const double* p, const double* bnd,
             double* S_rows, double* u_rows, double* logs) {
  for (int g = 0; g < b; g += WB_W) {
    wb_v st[NS], st1[NS], tv, pv[NP > 0 ? NP : 1], bv[NB], uv[NN], lv[NLOG];
    wb_gather(st, S0, NS, b, g);
    wb_gather(bv, bnd, NB, b, g);
    for (int i = 0; i < NP; ++i) pv[i] = wb_splat(p[i]);
    $step_arg
    $step_res
    for (int r = 0; r < R; ++r) {
      for (int e = 0; e < E; ++e) {
        tv = wb_splat(ts[r * E + e]);
        wb_step(arg, res);
        memcpy(st, st1, sizeof st);
        wb_put_step(lv, uv, r, e, b, g, logs, u_rows);
      }
      wb_put_row(st, r, b, g, S_rows);
    }
  }
  return 0;
}
