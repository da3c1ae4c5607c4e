/* The voltage-driven DEA plant's integration loop (host_ilc/robot/plant.py, VoltagePlant.run), compiled.
 *
 * The same arithmetic as the Python loop, operation for operation and in the same order, so that the two give
 * the same doubles: it must be compiled without floating-point contraction (-ffp-contract=off) and without
 * -ffast-math.  host_ilc.robot.plant_kernel builds and loads it; tests/test_plant_kernel.py checks the two
 * agree bit for bit. */

void hilc_plant_run(const double *v_cmd, long n, int sub, const double *ad, const double *bd, const double *relax,
                    const double *par, double *state, int *stuck_io, double *out_x, double *out_v, double *out_f,
                    unsigned char *out_s)
{
    const double k = par[0], k1 = par[1], k2 = par[2], k3 = par[3];
    const double alpha = par[4], beta = par[5], zeta = par[6], mass = par[7];
    const double r1 = relax[0], r2 = relax[1], r3 = relax[2];
    const int friction = zeta > 0.0;
    double x1 = state[0], x2 = state[1], x3 = state[2], x = state[3], v = state[4];
    int stuck = *stuck_io;
    for (long j = 0; j < n; j++) {
        const double vv = v_cmd[j];
        const double v2 = vv * vv;
        double fa = (alpha * x + beta) * v2;
        out_x[j] = x;
        out_v[j] = v;
        out_f[j] = fa > 0.0 ? fa : 0.0;
        out_s[j] = (unsigned char)stuck;
        for (int i = 0; i < sub; i++) {
            double s;
            fa = (alpha * x + beta) * v2;
            if (fa < 0.0)
                fa = 0.0;
            if (stuck) {
                const double fnet = fa - k * x - k1 * x1 - k2 * x2 - k3 * x3;
                if (-zeta <= fnet && fnet <= zeta) {
                    x1 *= r1;
                    x2 *= r2;
                    x3 *= r3;
                    continue;
                }
                s = fnet > 0.0 ? 1.0 : -1.0;
                stuck = 0;
            } else if (friction) {
                s = v > 0.0 ? 1.0 : -1.0;
            } else {
                s = 0.0;
            }
            const double u = (fa - zeta * s) / mass;
            const double n0 = ad[0] * x1 + ad[1] * x2 + ad[2] * x3 + ad[3] * x + ad[4] * v + bd[0] * u;
            const double n1 = ad[5] * x1 + ad[6] * x2 + ad[7] * x3 + ad[8] * x + ad[9] * v + bd[1] * u;
            const double n2 = ad[10] * x1 + ad[11] * x2 + ad[12] * x3 + ad[13] * x + ad[14] * v + bd[2] * u;
            const double n3 = ad[15] * x1 + ad[16] * x2 + ad[17] * x3 + ad[18] * x + ad[19] * v + bd[3] * u;
            const double n4 = ad[20] * x1 + ad[21] * x2 + ad[22] * x3 + ad[23] * x + ad[24] * v + bd[4] * u;
            x1 = n0;
            x2 = n1;
            x3 = n2;
            x = n3;
            v = n4;
            if (friction && v * s < 0.0) {
                v = 0.0;
                stuck = 1;
            }
        }
    }
    state[0] = x1;
    state[1] = x2;
    state[2] = x3;
    state[3] = x;
    state[4] = v;
    *stuck_io = stuck;
}
