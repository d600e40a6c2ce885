//! Fast-sample fast-hold (FSFH) lifting of the relay loop (Chen & Francis 1995, ch. 7).
//!
//! Each sampling period h is cut into N fast steps tau = h/N. The exogenous w is held over each
//! fast step and the error z is sampled at the start of each fast step; the N fast values of a
//! period are stacked into one vector. The control u_d is held over the whole period and y is
//! sampled at n h. Because every input of the continuous loop is then constant on each fast
//! step, the lifted plant is exact for these signals; in particular a loop-back delay
//! L = q tau is exact, realised by a delay line of past u_d and a delayed copy of P. With several
//! loop-back paths there is one delayed copy of P per distinct delay and one shared delay line,
//! long enough for the longest delay.
//!
//! Lifted state: X = [x (analog loop at n h); u_d[n-1], ..., u_d[n-d]; w[n-1], ..., w[n-m]]
//! where d = max_k ceil(q_k/N) and the w delay line exists only for a reference delay m > 0.
//!
//! The lifted matrices are produced by propagating, over the N fast steps, the linear map from
//! (X, w_lift, u_d) to the analog state: cost O(N n^2 (n + N)), no dense 2N x 2N inversions.

use crate::error::{Error, Result};
use crate::linalg::{self as la, M};
use crate::lti::GenPlant;
use crate::plant::{ContinuousLoop, RelayParams, StateLayout, MAX_REFERENCE_DELAY};

/// The lifted generalized plant plus the bookkeeping needed to interpret it.
#[derive(Clone, Debug)]
pub struct Lifted {
    /// w: 2N held fast samples, u: u_d (2); z: 2N fast samples, y: y_d (2). D21 = 0.
    pub plant: GenPlant,
    pub n: usize,
    pub m: usize,
    /// the distinct loop-back delays in fast steps, one per delayed copy of P (main path first)
    pub delay_steps: Vec<usize>,
    /// number of past u_d kept in the delay line
    pub u_delay_len: usize,
    /// analog state dimension (first block of the lifted state)
    pub analog_order: usize,
    /// where each analog filter's states sit in the first block
    pub layout: StateLayout,
}

impl Lifted {
    /// States that exist only to produce the loop-back sum_k G_k u(t - L_k): the delayed copies
    /// of P and the u_d delay line.
    pub fn loop_back_states(&self) -> Vec<usize> {
        let pd = self.layout.pd;
        (pd.0..pd.0 + pd.1).chain(self.analog_order..self.analog_order + 2 * self.u_delay_len).collect()
    }

    /// Every state but the loop-back ones.
    pub fn states_without_loop_back(&self) -> Vec<usize> {
        let lb = self.loop_back_states();
        (0..self.plant.order()).filter(|i| !lb.contains(i)).collect()
    }
}

/// Lifts the relay loop with `n` fast steps a period and reference delay `m` periods.
pub fn lift(p: &RelayParams, n: usize, m: usize) -> Result<Lifted> {
    p.validate(n)?;
    if m > MAX_REFERENCE_DELAY {
        return Err(Error::param("m", format!("reference delay must be in 0..={MAX_REFERENCE_DELAY} periods, got {m}")));
    }
    let cl = ContinuousLoop::new(p, m);
    let nx = cl.layout.n;
    let tau = p.h / n as f64;
    let (ad, bd) = la::c2d_zoh(&cl.a, &cl.b_all(), tau)?;
    let nd = cl.delays.len();
    let (bw, bu) = (la::block(&bd, 0, 0, nx, 2), la::block(&bd, 0, 2, nx, 2));
    let bud: Vec<M> = (0..nd).map(|k| la::block(&bd, 0, 4 + 2 * k, nx, 2)).collect();
    let bwd = la::block(&bd, 0, 4 + 2 * nd, nx, 2);
    let delay_steps = p.delays_in_steps(n)?;
    let du = delay_steps.iter().map(|q| q.div_ceil(n)).max().unwrap_or(0);
    let n_state = nx + 2 * du + 2 * n * m;
    let ncol = n_state + 2 * n + 2;
    // column indices in zeta = [X | w_lift | u_d]
    let col_u = n_state + 2 * n;
    let col_w = |k: usize| n_state + 2 * k;
    let col_past_u = |j: usize| nx + 2 * (j - 1); // u_d[n - j], j >= 1
    let col_past_w = |j: usize, k: usize| nx + 2 * du + 2 * n * (j - 1) + 2 * k; // fast sample k of w[n - j]
                                                                                 // the held signal seen through a delay of q fast steps during fast step k is u_d[n - j]
    let col_delayed_u = |q: usize, k: usize| {
        let (qa, qb) = (q / n, q % n);
        let j = if k >= qb { qa } else { qa + 1 };
        if j == 0 {
            col_u
        } else {
            col_past_u(j)
        }
    };
    let add_cols = |dst: &mut M, col: usize, src: &M| add_block(dst, 0, col, src);

    let mut phi = la::zeros(nx, ncol);
    la::put(&mut phi, 0, 0, &la::eye(nx));
    let mut c1 = la::zeros(2 * n, ncol);
    let mut c2 = la::zeros(2, ncol);
    for k in 0..n {
        let mut zk = &cl.cz * &phi;
        add_cols(&mut zk, col_u, &cl.dzu);
        la::put(&mut c1, 2 * k, 0, &zk);
        if k == 0 {
            c2 = &cl.cy * &phi;
            for (&q, dyud) in delay_steps.iter().zip(&cl.dyud) {
                add_cols(&mut c2, col_delayed_u(q, 0), dyud);
            }
        }
        let mut next = &ad * &phi;
        add_cols(&mut next, col_w(k), &bw);
        add_cols(&mut next, col_u, &bu);
        for (&q, bud) in delay_steps.iter().zip(&bud) {
            add_cols(&mut next, col_delayed_u(q, k), bud);
        }
        if m > 0 {
            add_cols(&mut next, col_past_w(m, k), &bwd);
        }
        phi = next;
    }
    // state update: analog part from phi, then shift both delay lines
    let mut next_state = la::zeros(n_state, ncol);
    la::put(&mut next_state, 0, 0, &phi);
    let i2 = la::eye(2);
    for j in 1..=du {
        let src = if j == 1 { col_u } else { col_past_u(j - 1) };
        add_block(&mut next_state, col_past_u(j), src, &i2);
    }
    let i2n = la::eye(2 * n);
    for j in 1..=m {
        let src = if j == 1 { col_w(0) } else { col_past_w(j - 1, 0) };
        add_block(&mut next_state, col_past_w(j, 0), src, &i2n);
    }
    let split =
        |mm: &M| (la::block(mm, 0, 0, mm.nrows(), n_state), la::block(mm, 0, n_state, mm.nrows(), 2 * n), la::block(mm, 0, col_u, mm.nrows(), 2));
    let (a, b1, b2) = split(&next_state);
    let (c1x, d11, d12) = split(&c1);
    let (c2x, d21, d22) = split(&c2);
    Ok(Lifted {
        plant: GenPlant { a, b1, b2, c1: c1x, c2: c2x, d11, d12, d21, d22 },
        n,
        m,
        delay_steps,
        u_delay_len: du,
        analog_order: nx,
        layout: cl.layout,
    })
}

/// dst[row.., col..] += src.
fn add_block(dst: &mut M, row: usize, col: usize, src: &M) {
    for i in 0..src.nrows() {
        for j in 0..src.ncols() {
            dst[(row + i, col + j)] += src[(i, j)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::Pulse;

    #[test]
    fn d11_is_strictly_block_lower_triangular() {
        let l = lift(&RelayParams::preset(Pulse::Square), 8, 0).unwrap();
        let d = &l.plant.d11;
        for i in 0..8 {
            for j in i..8 {
                assert_eq!(la::norm_max(&la::block(d, 2 * i, 2 * j, 2, 2)), 0.0, "block ({i},{j})");
            }
        }
        assert!(la::norm_max(&la::block(d, 2, 0, 2, 2)) > 0.0);
    }

    /// The loop-back states are exactly those only the loop-back needs: dropping them leaves z
    /// (from w and u_d) and y (from w) as they were, and y no longer sees u_d at all (the
    /// loop-back path is gone), and the two sets partition the state. Time-domain runs of both
    /// realisations on the same pseudo-random inputs.
    #[test]
    fn loop_back_states_carry_only_the_loop_back() {
        let mut p = RelayParams::preset(Pulse::Square);
        (p.l, p.f) = (1.5, 0.1);
        let l = lift(&p, 4, 1).unwrap();
        let (full, keep) = (&l.plant, l.states_without_loop_back());
        let lb = l.loop_back_states();
        // delayed P (2 states) and a delay line of two past u_d (4)
        assert_eq!((lb.len(), keep.len() + lb.len()), (6, full.order()));
        let cut = full.restrict(&keep);
        let mut seed = 0.37f64;
        let mut next = move || {
            seed = (seed * 9301.0 + 0.49297).fract();
            seed - 0.5
        };
        let (mut xf, mut xf0, mut xc) = (la::zeros(full.order(), 1), la::zeros(full.order(), 1), la::zeros(cut.order(), 1));
        let mut worst: f64 = 0.0;
        let mut y_u = 0.0; // |y| the full plant gets from u_d: the loop-back is really there
        for _ in 0..8 {
            let w = M::from_fn(full.n_w(), 1, |_, _| next());
            let u = M::from_fn(2, 1, |_, _| next());
            let u0 = la::zeros(2, 1);
            let zf = &full.c1 * &xf + &full.d11 * &w + &full.d12 * &u;
            let zc = &cut.c1 * &xc + &cut.d11 * &w + &cut.d12 * &u;
            let yf0 = &full.c2 * &xf0 + &full.d21 * &w + &full.d22 * &u0;
            let yc = &cut.c2 * &xc + &cut.d21 * &w + &cut.d22 * &u;
            let yf = &full.c2 * &xf + &full.d21 * &w + &full.d22 * &u;
            worst = worst.max(la::norm_max(&(&zf - &zc))).max(la::norm_max(&(&yf0 - &yc)));
            y_u = f64::max(y_u, la::norm_max(&(&yf - &yf0)));
            xf = &full.a * &xf + &full.b1 * &w + &full.b2 * &u;
            xf0 = &full.a * &xf0 + &full.b1 * &w + &full.b2 * &u0;
            xc = &cut.a * &xc + &cut.b1 * &w + &cut.b2 * &u;
        }
        assert!(worst < 1e-12, "dropping the loop-back states changed z or y by {worst:e}");
        assert!(y_u > 1.0, "the full plant's y does not see u_d ({y_u})");
    }

    #[test]
    fn state_dimensions_follow_the_delay() {
        let p = RelayParams::preset(Pulse::Square);
        let l = lift(&p, 16, 0).unwrap();
        // W 2 + P 2 + delayed P 2 + one past u_d (2)
        assert_eq!((l.plant.order(), l.delay_steps.clone(), l.u_delay_len), (8, vec![16], 1));
        let mut p2 = p.clone();
        p2.l = 1.5;
        let l2 = lift(&p2, 16, 0).unwrap();
        assert_eq!((l2.delay_steps.clone(), l2.u_delay_len, l2.plant.order()), (vec![24], 2, 10));
        let l3 = lift(&p, 4, 1).unwrap();
        assert_eq!(l3.plant.order(), 8 + 2 + 8);
    }
}
