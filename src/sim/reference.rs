//! A straightforward fixed-step simulation of the same relay loop: classical RK4 on the analog
//! ODE with a step h / steps_per_period, sampler and hold on the step grid. Written
//! independently of [`super::analog`] (its own right-hand side from F and P, its own delay
//! bookkeeping), it checks the exact simulator in the tests and is the benchmark's baseline.
//!
//! Requirements: every delay L_k and the v grid lie on the step grid (checked). P(s) =
//! 1/(0.001 s + 1) has a pole at -1000/h, so RK4 is stable only for steps below about 2.78e-3 h.
//! The loop gains are computed here from their definition (a1 a2 r_k and the carrier rotation),
//! not taken from the code under test; a time-varying channel is read period by period.

use crate::error::{Error, Result};
use crate::linalg::{self as la, M};
use crate::lti::Dss;
use crate::plant::{LoopPath, RelayParams};

/// Discrete controller for the reference: plain K(z) or u_d = y_d.
pub enum RefController<'a> {
    Forward,
    Filter(&'a Dss),
}

fn mv(m: &M, x: &[f64]) -> Vec<f64> {
    (0..m.nrows()).map(|i| (0..m.ncols()).map(|j| m[(i, j)] * x[j]).sum()).collect()
}

/// A 2-vector (I, Q) time series.
pub type Series = Vec<[f64; 2]>;

/// The loop-back channel during one period, as the reference reads it: the power amplifier's
/// gain a2 and the paths (r_k, L_k, carrier phase given or 2 pi f L_k).
pub type RefChannel = (f64, Vec<LoopPath>);

/// Simulates `periods` periods of the static relay `p` (every path of it); v is given as in
/// [`super::closed::Waveform`] (`per_period` intervals a period, values `start`, slopes `slope`
/// or none). Returns the integral of u over each of `rx_per_period` bins a period, and the
/// sampled y_d\[n\].
pub fn simulate_rk4(
    p: &RelayParams,
    k: RefController,
    per_period: usize,
    start: &[[f64; 2]],
    slope: &[[f64; 2]],
    rx_per_period: usize,
    steps_per_period: usize,
) -> Result<(Series, Series)> {
    let fixed = (p.a2, p.paths());
    simulate_rk4_channel(p, k, &|_| fixed.clone(), per_period, start, slope, rx_per_period, steps_per_period)
}

/// [`simulate_rk4`] with a time-varying loop-back channel: `channel(n)` is the channel during
/// period n (constant over [n h, (n+1) h); the number of paths may not change). Each path has
/// its own copy of P; when a path's delay changes, its copy restarts from P's own state at
/// n h - L_new, looked up in the stored trajectory (so the path carries u(t - L_new) exactly).
/// Every loop gain is computed here from the definition: a1 a2 r_k times the rotation
/// [[cos phi, sin phi], [-sin phi, cos phi]], phi = 2 pi f L_k (or the given phase).
#[allow(clippy::too_many_arguments)]
pub fn simulate_rk4_channel(
    p: &RelayParams,
    k: RefController,
    channel: &dyn Fn(usize) -> RefChannel,
    per_period: usize,
    start: &[[f64; 2]],
    slope: &[[f64; 2]],
    rx_per_period: usize,
    steps_per_period: usize,
) -> Result<(Series, Series)> {
    let h = p.h;
    let dt = h / steps_per_period as f64;
    if !steps_per_period.is_multiple_of(per_period) || !steps_per_period.is_multiple_of(rx_per_period) {
        return Err(Error::param("steps_per_period", "must be a multiple of the v and terminal grids"));
    }
    let in_steps = |l: f64| -> Result<usize> {
        let q = l / dt;
        if !(l >= 0.0) || (q - q.round()).abs() > 1e-9 {
            return Err(Error::param("L", "the reference integrator needs every L >= 0 on its step grid"));
        }
        Ok(q.round() as usize)
    };
    let gain_of = |a2: f64, path: &LoopPath| -> M {
        let phi = match path.phase_deg {
            Some(d) => d * std::f64::consts::PI / 180.0,
            None => 2.0 * std::f64::consts::PI * (p.f * path.l).rem_euclid(1.0),
        };
        let alpha = p.a1 * a2 * path.r;
        la::from_rows(&[vec![alpha * phi.cos(), alpha * phi.sin()], vec![-alpha * phi.sin(), alpha * phi.cos()]])
    };
    let periods = start.len() / per_period;
    let (f, pp) = (&p.anti_alias, &p.post);
    let (nf, np) = (f.order(), pp.order());
    let npath = channel(0).1.len();
    // state: [x_F, x_P, x_Pd,1 .. x_Pd,K, int u (2)]
    let n = nf + (1 + npath) * np + 2;
    let opd = |k: usize| nf + (1 + k) * np;
    let add = |a: Vec<f64>, b: Vec<f64>| -> Vec<f64> { a.iter().zip(b).map(|(x, y)| x + y).collect() };
    // u(t - L_k) of copy k: C_P x_Pd,k + D_P u_del,k
    let delayed_out = |x: &[f64], k: usize, u_del: [f64; 2]| add(mv(&pp.c, &x[opd(k)..opd(k) + np]), mv(&pp.d, &u_del));
    let deriv = |x: &[f64], v: [f64; 2], u_now: [f64; 2], u_del: &[[f64; 2]], g: &[M]| -> Vec<f64> {
        let mut e = v.to_vec();
        for (kk, gk) in g.iter().enumerate() {
            e = add(e, mv(gk, &delayed_out(x, kk, u_del[kk])));
        }
        let mut d = vec![0.0; n];
        d[..nf].copy_from_slice(&add(mv(&f.a, &x[..nf]), mv(&f.b, &e)));
        d[nf..nf + np].copy_from_slice(&add(mv(&pp.a, &x[nf..nf + np]), mv(&pp.b, &u_now)));
        for (kk, ud) in u_del.iter().enumerate() {
            d[opd(kk)..opd(kk) + np].copy_from_slice(&add(mv(&pp.a, &x[opd(kk)..opd(kk) + np]), mv(&pp.b, ud)));
        }
        let u = add(mv(&pp.c, &x[nf..nf + np]), mv(&pp.d, &u_now));
        d[n - 2] = u[0];
        d[n - 1] = u[1];
        d
    };
    let y_of = |x: &[f64], v: [f64; 2], u_del: &[[f64; 2]], g: &[M]| -> [f64; 2] {
        let mut e = v.to_vec();
        for (kk, gk) in g.iter().enumerate() {
            e = add(e, mv(gk, &delayed_out(x, kk, u_del[kk])));
        }
        let y = add(mv(&f.c, &x[..nf]), mv(&f.d, &e));
        [y[0], y[1]]
    };
    let v_at = |step: usize, frac: f64| -> [f64; 2] {
        // time = (step + frac) dt
        let spi = steps_per_period / per_period;
        let i = step / spi;
        let off = ((step % spi) as f64 + frac) * dt;
        let s = if slope.is_empty() { [0.0; 2] } else { slope[i] };
        [start[i][0] + s[0] * off, start[i][1] + s[1] * off]
    };
    let mut x = vec![0.0; n];
    let mut ud_hist: Vec<[f64; 2]> = Vec::with_capacity(periods);
    // P's state at the start of every step (for restarting a copy after a delay change)
    let mut xp_hist: Vec<Vec<f64>> = Vec::new();
    let mut kx = match &k {
        RefController::Filter(kk) => vec![0.0; kk.order()],
        RefController::Forward => vec![],
    };
    // u_del at global step index s for a delay of ql steps: u_d[floor((s - ql) / spp)]
    let ud_at = |hist: &Vec<[f64; 2]>, s: usize, ql: usize| -> [f64; 2] {
        if s < ql {
            [0.0; 2]
        } else {
            let idx = (s - ql) / steps_per_period;
            if idx < hist.len() {
                hist[idx]
            } else {
                [f64::NAN; 2]
            }
        }
    };
    let mut out = vec![[0.0; 2]; periods * rx_per_period];
    let mut ys = Vec::with_capacity(periods);
    let spr = steps_per_period / rx_per_period;
    let mut ql_now: Vec<Option<usize>> = vec![None; npath];
    for nper in 0..periods {
        let s0 = nper * steps_per_period;
        let (a2, paths) = channel(nper);
        if paths.len() != npath {
            return Err(Error::param("channel", "the number of paths may not change"));
        }
        let g: Vec<M> = paths.iter().map(|path| gain_of(a2, path)).collect();
        for (kk, path) in paths.iter().enumerate() {
            let ql = in_steps(path.l)?;
            if ql_now[kk].is_some_and(|old| old != ql) {
                // the copy restarts from P's state at t - L_new (zero before t = 0)
                let xp = if ql <= s0 { xp_hist[s0 - ql].clone() } else { vec![0.0; np] };
                x[opd(kk)..opd(kk) + np].copy_from_slice(&xp);
            }
            ql_now[kk] = Some(ql);
        }
        let ql: Vec<usize> = ql_now.iter().map(|q| q.unwrap_or(0)).collect();
        let u_del: Vec<[f64; 2]> = ql.iter().map(|&q| ud_at(&ud_hist, s0, q)).collect();
        // sampler (L > 0 assumed when P has feedthrough into y; checked via NaN)
        let y = y_of(&x, v_at(s0, 0.0), &u_del, &g);
        if !(y[0].is_finite() && y[1].is_finite()) {
            return Err(Error::param("L", "the reference integrator does not solve the L = 0 algebraic loop"));
        }
        let u = match &k {
            RefController::Forward => y,
            RefController::Filter(kk) => {
                let u = add(mv(&kk.c, &kx), mv(&kk.d, &y));
                kx = add(mv(&kk.a, &kx), mv(&kk.b, &y));
                [u[0], u[1]]
            }
        };
        ys.push(y);
        ud_hist.push(u);
        for j in 0..steps_per_period {
            let s = s0 + j;
            xp_hist.push(x[nf..nf + np].to_vec());
            let ud: Vec<[f64; 2]> = ql.iter().map(|&q| ud_at(&ud_hist, s, q)).collect();
            let i0 = [x[n - 2], x[n - 1]];
            let k1 = deriv(&x, v_at(s, 0.0), u, &ud, &g);
            let x2: Vec<f64> = x.iter().zip(&k1).map(|(a, b)| a + 0.5 * dt * b).collect();
            let k2 = deriv(&x2, v_at(s, 0.5), u, &ud, &g);
            let x3: Vec<f64> = x.iter().zip(&k2).map(|(a, b)| a + 0.5 * dt * b).collect();
            let k3 = deriv(&x3, v_at(s, 0.5), u, &ud, &g);
            let x4: Vec<f64> = x.iter().zip(&k3).map(|(a, b)| a + dt * b).collect();
            let k4 = deriv(&x4, v_at(s, 1.0), u, &ud, &g);
            for i in 0..n {
                x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
            let bin = nper * rx_per_period + j / spr;
            out[bin][0] += x[n - 2] - i0[0];
            out[bin][1] += x[n - 1] - i0[1];
        }
    }
    Ok((out, ys))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::Pulse;

    /// The documented requirements: the step grid must hold the v grid, the terminal bins and
    /// every delay; each violation is refused by name, the same run on the grid accepted.
    #[test]
    fn grids_off_the_step_grid_are_refused() {
        let p = RelayParams::preset(Pulse::Square);
        let v = [[1.0, 0.0]; 4];
        let run = |p: &RelayParams, per: usize, rx: usize, steps: usize| {
            simulate_rk4(p, RefController::Forward, per, &v[..per * (4 / per)], &[], rx, steps).map(|_| ()).map_err(|e| e.to_string())
        };
        run(&p, 2, 4, 400).unwrap();
        for (per, rx, steps) in [(2, 3, 400), (3, 4, 400), (4, 4, 402)] {
            let e = run(&p, per, rx, steps).unwrap_err();
            assert!(e.contains("steps_per_period"), "v grid {per}, bins {rx}, steps {steps}: {e}");
        }
        let off = RelayParams { l: 1.0 + 0.5 / 400.0, ..p.clone() };
        assert!(run(&off, 2, 4, 400).unwrap_err().contains("`L`"));
        run(&off, 2, 4, 800).unwrap();
    }
}
