#!/usr/bin/env python3
"""Golden cases for the GM-ODE sampler (CONVENTIONS §7), computed with the plain-Python formulas of
`notes/gmflow_math.py` (standard library only, no torch). Writes `conformance/sampler_golden.json`,
which `tests/sampler_golden.rs` replays against `unipose9d::sampler`.

Two "networks" that both languages implement exactly (double precision):
  * `oracle`: the exact u-GM of a Gaussian-mixture data distribution (`GMData.net_u`);
  * `affine`: an arbitrary GM whose means, logits and log-std are affine in x_t and t/1000
      mu_u[k][c] = A[k][c] + B[k][c] * x[c] + D[k][c] * (t / 1000)
      logit[k]   = L[k] + sum_c W[k][c] * x[c]
      logstd     = s0 + s1 * (t / 1000)

Usage: python3 conformance/sampler_golden.py [--gmflow PATH/TO/gmflow_math.py] [--out FILE]
"""
import argparse
import importlib.util
import json
import os
import random

HERE = os.path.dirname(os.path.abspath(__file__))


def load_gmflow(path):
    spec = importlib.util.spec_from_file_location('gmflow_math', path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--gmflow', required=True,
                    help='a plain-Python statement of the formulas of docs/SAMPLER.md')
    ap.add_argument('--out', default=os.path.join(HERE, 'sampler_golden.json'))
    args = ap.parse_args()
    g = load_gmflow(args.gmflow)

    rng = random.Random(20261213)
    C = 6
    data = g.GMData(5, C, 0.3, rng)

    Ka = 4
    aff = dict(
        A=[[rng.gauss(0, 1) for _ in range(C)] for _ in range(Ka)],
        B=[[rng.uniform(-0.5, 0.5) for _ in range(C)] for _ in range(Ka)],
        D=[[rng.gauss(0, 0.5) for _ in range(C)] for _ in range(Ka)],
        L=[rng.gauss(0, 1) for _ in range(Ka)],
        W=[[rng.gauss(0, 0.3) for _ in range(C)] for _ in range(Ka)],
        s0=-0.7, s1=0.4)

    def affine_net(x, t):
        tau = t / g.T_SCALE
        means = [[aff['A'][k][c] + aff['B'][k][c] * x[c] + aff['D'][k][c] * tau for c in range(C)]
                 for k in range(Ka)]
        logits = [aff['L'][k] + sum(aff['W'][k][c] * x[c] for c in range(C)) for k in range(Ka)]
        return dict(means=means, logw=g.log_softmax(logits), logstd=aff['s0'] + aff['s1'] * tau)

    nets = {'oracle': data.net_u, 'affine': affine_net}
    B = 5
    x_init = [[rng.gauss(0, 1) for _ in range(C)] for _ in range(B)]

    runs = []
    for net_name in ('oracle', 'affine'):
        for (steps, subs, order, shift) in [(16, 2, 1, 1.0), (16, 2, 2, 1.0), (4, 3, 1, 3.0), (5, 3, 2, 3.0)]:
            finals, inputs, times = [], [], None
            for z in x_init:
                calls = []

                def net(x, t, _n=nets[net_name], _calls=calls):
                    _calls.append((t, list(x)))
                    return _n(x, t)

                finals.append(g.gm_ode_sample(net, z, steps, subs, order=order, shift=shift))
                inputs.append([x for _, x in calls])
                times = [t for t, _ in calls]
            runs.append(dict(net=net_name, num_steps=steps, num_substeps=subs, order=order, shift=shift,
                             net_times=times,
                             # step_inputs[i][b] = x fed to the network at step i for item b
                             step_inputs=[[inputs[b][i] for b in range(B)] for i in range(steps)],
                             final=finals))

    # posterior means of the oracle x0-GM (CONVENTIONS §7 post_mean) at random points
    post = []
    for _ in range(8):
        s_src = rng.uniform(0.05, 1.0)
        s_t = s_src * rng.uniform(0.3, 0.99)
        x_src = [rng.gauss(0, 1) for _ in range(C)]
        x_t = [rng.gauss(0, 1) for _ in range(C)]
        gm = data.x0_posterior(x_src, s_src)
        post.append(dict(gm=gm, x_t=x_t, x_src=x_src, sigma_t=s_t, sigma_src=s_src,
                         mean=g.posterior_mean_v2(gm, x_t, x_src, s_t, s_src)))

    out = dict(schema_version=1,
               generator='conformance/sampler_golden.py (notes/gmflow_math.py, Python floats)',
               channels=C,
               oracle=dict(m0=data.m0, logpi=data.logpi, s0=data.s0),
               affine=aff,
               x_init=x_init,
               runs=runs,
               posterior_mean=post)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, 'w') as f:
        json.dump(out, f, indent=None, separators=(',', ':'))
        f.write('\n')
    print(f'wrote {args.out}: {len(runs)} sampler runs × {B} items, {len(post)} posterior means')


if __name__ == '__main__':
    main()
