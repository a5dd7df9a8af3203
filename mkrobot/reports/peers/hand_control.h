/* The robust control step of the paper's printed model written by hand from its closed forms
 * (docs/design.md, sections 2-4): the floor of mkrobot bench's table. Included once per
 * precision by a file that defines
 *   MK_HAND_REAL (double or float), MK_HAND(name) (name with the precision's suffix),
 *   MK_HAND_SINCOS2(xa, xb, &sa, &ca, &sb, &cb) (the sines and cosines of two angles)
 * after the robot's parameters MK_HAND_R, _D, _L, _LC, _RC, _MC, _MO, _MK, _K1, _K2, _G (SI
 * units, as double literals: every constant below is folded by the compiler from them and
 * rounded once to MK_HAND_REAL).
 *
 * With a = M11, b = M12, c = M13, e = M33, and a + b constant for this model:
 *   M (e1 - e2) = (a - b) (e1 - e2), and [[a + b, 2c], [c, e]] for the symmetric part;
 *   pi = P M^-1 N = ((e - c) S + (a + b - 2c) N3) / det2, det2 = (a + b) e - 2 c^2,
 *   S = N1 + N2; kappa = Q M^-1 N = (N2 - N1) / ((a - b) d);
 *   u1 + u2 = q det2 / (beta (e - c)), u2 - u1 = v2 (a - b) d / beta, beta = 2 d^2 / R;
 *   y'' = (q - pi) (c_t, s_t) + eta123 theta' (-s_t, c_t);
 *   pi' = pi_alpha eta3 / R + grad pi . (q c_q + v2 c_v - M^-1 N), c_v = d/2 (-1, 1, 0),
 *   c_q = (e, e, -2c) / (2 (e - c)); h = grad pi . c_v;
 *   g = -(pi'|v=0) (c_t, s_t) + (2 (q - pi) theta' - eta123 kappa) (-s_t, c_t)
 *       - eta123 theta'^2 (c_t, s_t);  D = [(c_t, s_t), eta123 (-s_t, c_t) - h (c_t, s_t)].
 */
typedef MK_HAND_REAL mk_hand_real;

#define MK_HAND_C(x) ((mk_hand_real)(x))

void MK_HAND(mk_hand_control_robust)(const mk_hand_real *s, const mk_hand_real *qp,
                                     const mk_hand_real *ref, const mk_hand_real *k,
                                     const mk_hand_real *eps, mk_hand_real *u,
                                     mk_hand_real *qdot)
{
  /* constants of the model, folded at compile time (a + b = sab for this model) */
  const mk_hand_real inv_d = MK_HAND_C(1.0 / MK_HAND_D);
  const mk_hand_real inv_r = MK_HAND_C(1.0 / MK_HAND_R);
  const mk_hand_real two_jl = MK_HAND_C(2.0 * MK_HAND_MC * MK_HAND_L * MK_HAND_L);
  const mk_hand_real sab = MK_HAND_C((2.0 * MK_HAND_MC + 2.0 * MK_HAND_MO + 8.0 * MK_HAND_MK) * MK_HAND_D * MK_HAND_D);
  const mk_hand_real dab0 = MK_HAND_C((2.0 / 3.0 * MK_HAND_MO + 8.0 * MK_HAND_MK) * MK_HAND_D * MK_HAND_D
                                      + 2.0 * MK_HAND_MK * MK_HAND_R * MK_HAND_R
                                      + 2.0 * MK_HAND_MC * (MK_HAND_LC * MK_HAND_LC / 3.0 + MK_HAND_RC * MK_HAND_RC / 2.0));
  const mk_hand_real c0 = MK_HAND_C((MK_HAND_MC + MK_HAND_MO + 4.0 * MK_HAND_MK) * MK_HAND_D * MK_HAND_D);
  const mk_hand_real c1 = MK_HAND_C(MK_HAND_MC * MK_HAND_L / MK_HAND_R * MK_HAND_D * MK_HAND_D);
  const mk_hand_real ec0 = MK_HAND_C(MK_HAND_MC / (MK_HAND_R * MK_HAND_R)
                                     * (MK_HAND_L * MK_HAND_L + MK_HAND_RC * MK_HAND_RC / 2.0) * MK_HAND_D * MK_HAND_D);
  const mk_hand_real s2c0 = MK_HAND_C((2.0 * MK_HAND_MC + 2.0 * MK_HAND_MO + 8.0 * MK_HAND_MK) * MK_HAND_D * MK_HAND_D
                                      - 2.0 * (MK_HAND_MC + MK_HAND_MO + 4.0 * MK_HAND_MK) * MK_HAND_D * MK_HAND_D);
  const mk_hand_real two_c1 = MK_HAND_C(2.0 * MK_HAND_MC * MK_HAND_L / MK_HAND_R * MK_HAND_D * MK_HAND_D);
  const mk_hand_real cm = MK_HAND_C(MK_HAND_MC * MK_HAND_L);
  const mk_hand_real cl = MK_HAND_C(2.0 * MK_HAND_MC * MK_HAND_L * MK_HAND_L / MK_HAND_R);
  const mk_hand_real cq = MK_HAND_C(MK_HAND_MC * MK_HAND_L * MK_HAND_D * MK_HAND_D / (MK_HAND_R * MK_HAND_R));
  const mk_hand_real cg = MK_HAND_C(MK_HAND_MC * MK_HAND_G * MK_HAND_L * MK_HAND_D * MK_HAND_D / MK_HAND_R);
  const mk_hand_real f1 = MK_HAND_C(4.0 * MK_HAND_D * MK_HAND_D * MK_HAND_K1 / (MK_HAND_R * MK_HAND_R));
  const mk_hand_real f2 = MK_HAND_C(4.0 * MK_HAND_D * MK_HAND_D * MK_HAND_K2 / (MK_HAND_R * MK_HAND_R));
  const mk_hand_real lr = MK_HAND_C(MK_HAND_L / MK_HAND_R);
  const mk_hand_real half_th = MK_HAND_C(MK_HAND_R / (2.0 * MK_HAND_D));
  const mk_hand_real d_beta = MK_HAND_C(MK_HAND_R / (2.0 * MK_HAND_D));    /* d / beta */
  const mk_hand_real half_beta = MK_HAND_C(MK_HAND_R / (4.0 * MK_HAND_D * MK_HAND_D));
  const mk_hand_real half_d = MK_HAND_C(MK_HAND_D / 2.0);
  const int same_friction = MK_HAND_K1 == MK_HAND_K2;    /* folded: drops f2 - f1 terms */

  const mk_hand_real q = qp[0], e1 = s[5], e2 = s[6], e3 = s[7];
  const mk_hand_real th = half_th * (s[3] - s[2]);
  mk_hand_real sa, ca, st, ct;
  MK_HAND_SINCOS2(s[4], th, &sa, &ca, &st, &ct);
  const mk_hand_real w = e2 - e1, eta = (e1 + e2) + e3, thd = w * inv_d;

  /* M: a + b = sab, a - b = dab, c, e; e - c, a + b - 2c, det2 and their alpha slopes */
  const mk_hand_real sa2 = sa * sa;
  const mk_hand_real dab = dab0 + two_jl * sa2;
  const mk_hand_real c = c0 + c1 * ca, ec = ec0 + c1 * ca, e = c + ec;
  const mk_hand_real s2c = s2c0 - two_c1 * ca;
  const mk_hand_real det2 = sab * e - 2.0f * (c * c);
  const mk_hand_real dc = -c1 * sa;                     /* c' = e' / 2 */
  const mk_hand_real ddet2 = 2.0f * (dc * s2c);

  /* N: S = N1 + N2, N2 - N1, N3 = sa n3b, and their slopes */
  const mk_hand_real t1 = cm * (w * w), t2 = cq * (e3 * e3), rl = 1.0f + lr * ca;
  const mk_hand_real fr = same_friction ? f1 * (e1 + e2) : f1 * e1 + f2 * e2;
  const mk_hand_real S = fr - 2.0f * (sa * (t1 + t2));
  const mk_hand_real S_a = -2.0f * (ca * (t1 + t2));
  const mk_hand_real n3b = cg - t1 * rl - t2, n3 = sa * n3b;
  const mk_hand_real n3_a = ca * n3b + lr * (t1 * sa2);
  const mk_hand_real dn = 2.0f * (sa * w) * (cm * eta + cl * (ca * e3))
                          + (same_friction ? f1 * w : f2 * e2 - f1 * e1);

  /* pi = P M^-1 N, its gradient (sums), its slope; kappa = Q M^-1 N; x = M^-1 N */
  const mk_hand_real inv_det2 = 1.0f / det2, inv_dab = 1.0f / dab, inv_ec = 1.0f / ec;
  const mk_hand_real pi = (ec * S + s2c * n3) * inv_det2;
  const mk_hand_real smw = cm * (sa * w);
  const mk_hand_real psum = ec * (f1 + f2) * inv_det2;                      /* p1 + p2 */
  const mk_hand_real pdiff = (same_friction ? -8.0f * (ec * smw) : ec * ((f2 - f1) - 8.0f * smw))
                             * inv_det2 - 4.0f * (s2c * smw * rl) * inv_det2;   /* p2 - p1 */
  const mk_hand_real p3 = -2.0f * (cq * (sa * e3)) * (2.0f * ec + s2c) * inv_det2;
  const mk_hand_real p_a = (dc * (S - 2.0f * n3) + ec * S_a + s2c * n3_a - pi * ddet2) * inv_det2;
  const mk_hand_real kappa = dn * inv_dab * inv_d, x12 = -dn * inv_dab;        /* x1 - x2 */
  const mk_hand_real sig = (e * S - 2.0f * (c * n3)) * inv_det2;               /* x1 + x2 */
  const mk_hand_real x3 = (sab * n3 - c * S) * inv_det2;
  const mk_hand_real grad_x = 0.5f * (psum * sig - pdiff * x12) + p3 * x3;
  const mk_hand_real pq = (e * psum - 2.0f * (c * p3)) * (0.5f * inv_ec);

  /* decoupling: y', y'', g, D */
  const mk_hand_real along = q - pi;
  const mk_hand_real yd1 = eta * ct, yd2 = eta * st, turn = eta * thd;
  const mk_hand_real ydd1 = along * ct - turn * st, ydd2 = along * st + turn * ct;
  const mk_hand_real pid0 = p_a * (e3 * inv_r) + q * pq - grad_x;
  const mk_hand_real h = half_d * pdiff;
  const mk_hand_real side = 2.0f * (along * thd) - eta * kappa;
  const mk_hand_real fwd = -pid0 - turn * thd;
  const mk_hand_real g1 = fwd * ct - side * st, g2 = fwd * st + side * ct;
  const mk_hand_real D12 = -yd2 - h * ct, D22 = yd1 - h * st;

  /* regulator and the robust law (D11 = ct, D21 = st: D11^2 + D21^2 = 1 is not used) */
  const mk_hand_real r1 = ref[6] - k[2] * (ydd1 - ref[4]) - k[1] * (yd1 - ref[2])
                          - k[0] * (s[0] - ref[0]) - g1;
  const mk_hand_real r2 = ref[7] - k[5] * (ydd2 - ref[5]) - k[4] * (yd2 - ref[3])
                          - k[3] * (s[1] - ref[1]) - g2;
  const mk_hand_real a11 = ct * ct + D12 * D12 + eps[0], a22 = st * st + D22 * D22 + eps[1];
  const mk_hand_real a12 = ct * st + D12 * D22;
  const mk_hand_real inv_a = 1.0f / (a11 * a22 - a12 * a12);
  const mk_hand_real z1 = (a22 * r1 - a12 * r2) * inv_a, z2 = (a11 * r2 - a12 * r1) * inv_a;
  const mk_hand_real v1 = ct * z1 + st * z2, v2 = D12 * z1 + D22 * z2;

  /* the input map: u1 + u2 = q det2 / (beta (e - c)), u2 - u1 = v2 (a - b) d / beta */
  const mk_hand_real half_sum = q * det2 * half_beta * inv_ec, half_diff = 0.5f * (v2 * dab * d_beta);
  u[0] = half_sum - half_diff;
  u[1] = half_sum + half_diff;
  qdot[0] = v1;
}
