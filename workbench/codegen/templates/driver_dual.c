
/* pre (vectorised; it also gives the closest approach at the step's starting state, which post
   appends to the log) -> stage A of the dual, UNROLLED (vectorised) when a lane's (145) is not kept
   -> the full solver per lane where stage A did not meet (146) -> post (vectorised).  A lane
   takes branch 0 of the step's Function.conditional exactly where the step does: where
   (long long) c == 0, the conversion of CasADi's generated Switch (casadi_to_int). */
int wb_chunk(int b, int R, const double* S0, const double* ts, const double* p, const double* bnd,
             double* S_rows, double* u_rows, double* logs) {
  /* the full solver's work space on this call's stack: concurrent calls (threads) share nothing */
  casadi_real wb_w[FULL_W > 0 ? FULL_W : 1];
  casadi_int wb_iw[FULL_IW > 0 ? FULL_IW : 1];
  const casadi_real* wb_arg[FULL_ARG > 0 ? FULL_ARG : 1];
  casadi_real* wb_res[FULL_RES > 0 ? FULL_RES : 1];
  double sB[NK * NN], snu[NK], su1[NN], slo[NN], shi[NN], sw1[NWARM], su[NN], sit, swn[NWARM], sok;
  for (int g = 0; g < b; g += WB_W) {
    wb_v st[NS], tv, pv[NP > 0 ? NP : 1], bv[NB];
    wb_v zr[NZ], Bv[NK * NN], nuv[NK], upv[NN], lov[NN], hiv[NN], ins;
    wb_v uA[NN], wA[NWARM], itA, okA;
    wb_v uv[NN], itv, zn[NZ], lv[NLOG], sepv[NSEP];
    wb_gather(st, S0, NS, b, g);
    wb_gather(bv, bnd, NB, b, g);
    for (int i = 0; i < NP; ++i) pv[i] = wb_splat(p[i]);
    $pre_arg
    $pre_res  /* sepv: the closest approach at st */
    $a_arg
    $a_res
    $post_arg
    $post_res
    for (int r = 0; r < R; ++r) {
      for (int e = 0; e < E; ++e) {
        tv = wb_splat(ts[r * E + e]);
        wb_pre(pre_arg, pre_res);
        memcpy(uv, upv, sizeof uv);
        itv = wb_splat(0.0);
        int any = 0;
        for (int l = 0; l < WB_W; ++l) any |= (long long) ins[l] == 0;
        if (any) {
          wb_short(a_arg, a_res);
          for (int l = 0; l < WB_W; ++l) {
            if ((long long) ins[l] != 0) continue;  /* (145) kept: u, the warm start, 0 iterations */
            if ((long long) okA[l] != 0) {  /* stage A met (146) */
              for (int i = 0; i < NN; ++i) uv[i][l] = uA[i][l];
              for (int i = 0; i < NWARM; ++i) st[NZ + i][l] = wA[i][l];
              itv[l] = itA[l];
              continue;
            }
            for (int i = 0; i < NK * NN; ++i) sB[i] = Bv[i][l];
            for (int i = 0; i < NK; ++i) snu[i] = nuv[i][l];
            for (int i = 0; i < NN; ++i) { su1[i] = uA[i][l]; slo[i] = lov[i][l]; shi[i] = hiv[i][l]; }
            for (int i = 0; i < NWARM; ++i) sw1[i] = wA[i][l];
            $full_arg
            $full_res
            FULL(wb_arg, wb_res, wb_iw, wb_w, 0);
            for (int i = 0; i < NN; ++i) uv[i][l] = su[i];
            for (int i = 0; i < NWARM; ++i) st[NZ + i][l] = swn[i];
            itv[l] = itA[l] + sit;
          }
        }
        wb_post(post_arg, post_res);
        for (int i = 0; i < NZ; ++i) st[i] = zn[i];
        wb_put_step(lv, uv, r, e, b, g, logs, u_rows);
      }
      wb_put_row(st, r, b, g, S_rows);
    }
  }
  return 0;
}
