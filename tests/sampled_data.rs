//! The exact sampled-data norm against closed forms and against the Richardson limit of FSFH
//! re-liftings (an independent route: no Hamiltonian, only the lifted plant of `lifting`).

use sdrelay::design::{design_preset, lifted_norm, DesignOptions};
use sdrelay::hinf::hinf_norm;
use sdrelay::linalg::{self as la, M};
use sdrelay::lti::Dss;
use sdrelay::plant::Pulse;
use sdrelay::sampled_data::{sampled_data_norm, SampledDataPlant};

fn m(rows: &[&[f64]]) -> M {
    la::from_rows(&rows.iter().map(|r| r.to_vec()).collect::<Vec<_>>())
}

fn static_gain(k: M) -> Dss {
    Dss { a: la::zeros(0, 0), b: la::zeros(0, k.ncols()), c: la::zeros(k.nrows(), 0), d: k }
}

/// dx = A x + B1 w + B2 u, z = C1 x + D12 u, y = C2 x (one input u, one measurement y).
fn plant(h: f64, a: M, b1: M, b2: M, c1: M, d12: M, c2: M) -> SampledDataPlant {
    let (nz, nw, ny, nu) = (c1.nrows(), b1.ncols(), c2.nrows(), b2.ncols());
    SampledDataPlant::new(h, a, b1, b2, c1, &la::zeros(nz, nw), d12, c2, &la::zeros(ny, nw), la::zeros(ny, nu)).unwrap()
}

fn exact(p: &SampledDataPlant, k: &Dss) -> f64 {
    let n = sampled_data_norm(p, k, 1e-10, None).unwrap();
    assert!(n.lower <= n.upper && n.upper <= n.lower * (1.0 + 1e-8), "{n:?}");
    n.upper
}

/// With K = 0 the loop is LTI: its L2-induced norm is the H-infinity norm of b c/(s + a), |b c|/a,
/// and of the resonance 1/(s^2 + 2 zeta s + 1), 1/(2 zeta sqrt(1 - zeta^2)) (peak between samples:
/// the equivalent discrete plant must fold it correctly).
#[test]
fn zero_controller_gives_the_continuous_hinf_norm() {
    let (a, b, c) = (0.7, 1.3, 0.9);
    for h in [1.0, 0.3, 5.0] {
        let p = plant(h, m(&[&[-a]]), m(&[&[b]]), m(&[&[0.4]]), m(&[&[c]]), m(&[&[0.0]]), m(&[&[1.0]]));
        let got = exact(&p, &static_gain(la::zeros(1, 1)));
        let want = b * c / a;
        assert!((got - want).abs() < 1e-8 * want, "h = {h}: {got} vs {want}");
    }
    for zeta in [0.1, 0.3] {
        let p = plant(
            1.0,
            m(&[&[0.0, 1.0], &[-1.0, -2.0 * zeta]]),
            m(&[&[0.0], &[1.0]]),
            m(&[&[0.0], &[1.0]]),
            m(&[&[1.0, 0.0]]),
            m(&[&[0.0]]),
            m(&[&[1.0, 0.0]]),
        );
        let got = exact(&p, &static_gain(la::zeros(1, 1)));
        let want = 1.0 / (2.0 * zeta * (1.0 - zeta * zeta).sqrt());
        assert!((got - want).abs() < 1e-8 * want, "zeta = {zeta}: {got} vs {want}");
    }
}

/// z = k y_d held (the sampler, the discrete gain and the hold, nothing between samples but the
/// hold): y_d\[j\] = c int e^{-a (j h - s)} b w(s) ds, so (S F)(S F)* is the Toeplitz operator of
/// r(j h) = (b c)^2 e^{-a h |j|} / (2 a), whose symbol peaks at theta = 0:
/// ||T||^2 = h k^2 (b c)^2 (1 + rho) / (2 a (1 - rho)), rho = e^{-a h}.
#[test]
fn sampled_and_held_first_order_signal_is_closed_form() {
    for &(a, b, c, k, h) in &[(0.7, 1.3, 0.9, 2.0, 1.0), (3.0, 1.0, 1.0, -0.5, 0.25), (0.05, 2.0, 0.5, 1.0, 2.0)] {
        let p = plant(h, m(&[&[-a]]), m(&[&[b]]), m(&[&[0.0]]), m(&[&[0.0]]), m(&[&[1.0]]), m(&[&[c]]));
        let got = exact(&p, &static_gain(m(&[&[k]])));
        let rho = (-a * h).exp();
        let want = (h * k * k * (b * c).powi(2) * (1.0 + rho) / (2.0 * a * (1.0 - rho))).sqrt();
        assert!((got - want).abs() < 1e-8 * want, "a = {a}, h = {h}: {got} vs {want}");
    }
}

/// Degenerate plants, where the level iteration has nothing to bracket (nu(gamma) = 0 at every
/// level): w reaching nothing (B1 = 0) or z seeing nothing (C1 = 0, D12 = 0) gives the norm 0 in
/// closed form, at once; an unstable loop is still refused. (C1 = 0 with D12 != 0 is the
/// sampled-and-held case above.)
#[test]
fn plants_without_a_w_or_z_path_have_norm_zero() {
    let k = static_gain(m(&[&[-0.5]]));
    for (b1, c1, d12) in [(0.0, 0.9, 0.2), (1.3, 0.0, 0.0), (0.0, 0.0, 0.0)] {
        let p = plant(1.0, m(&[&[-0.7]]), m(&[&[b1]]), m(&[&[0.4]]), m(&[&[c1]]), m(&[&[d12]]), m(&[&[1.0]]));
        let n = sampled_data_norm(&p, &k, 1e-6, None).unwrap_or_else(|e| panic!("B1 = {b1}, C1 = {c1}, D12 = {d12}: {e}"));
        assert_eq!((n.upper, n.lower, n.evaluations), (0.0, 0.0, 0), "B1 = {b1}, C1 = {c1}");
        assert!(n.spectral_radius < 1.0);
    }
    // s = +0.5 with B1 = 0: still an unstable loop, refused with its spectral radius
    let p = plant(1.0, m(&[&[0.5]]), m(&[&[0.0]]), m(&[&[0.4]]), m(&[&[1.0]]), m(&[&[0.0]]), m(&[&[1.0]]));
    let e = sampled_data_norm(&p, &static_gain(la::zeros(1, 1)), 1e-6, None).unwrap_err().to_string();
    assert!(e.contains("unstable") && e.contains("spectral radius"), "{e}");
}

/// An independent lower bound: w held on N fast steps (a subspace of L2, so the norm can only be
/// lower, and nested for N = 2^j), with the *exact* error energy of every fast step (Gramian of z
/// over the step; no sampling of z). No Hamiltonian, no lifting module: matrix exponentials and
/// the discrete norm only. Returns the norm of the loop closed by `k` on `p`.
fn held_input_energy_norm(p: &SampledDataPlant, k: &Dss, n_fast: usize) -> f64 {
    let (n, nw, nu) = (p.order(), p.b1.ncols(), p.n_u());
    let tau = p.h / n_fast as f64;
    let nl = n + nw + nu;
    // local dynamics of [x; w; u] with w and u constant over a fast step
    let mut f = la::zeros(nl, nl);
    la::put(&mut f, 0, 0, &p.a);
    la::put(&mut f, 0, n, &p.b1);
    la::put(&mut f, 0, n + nw, &p.b2);
    let cz = la::hcat(&[&p.c1, &la::zeros(p.c1.nrows(), nw), &p.d12]);
    // Gramian int_0^tau e^{F's} Cz'Cz e^{Fs} ds, doubled up from a short step (a Van Loan
    // exponential over tau itself would carry e^{+1000 tau} for the post filter)
    let steps = 20;
    let mut e = la::expm(&la::scale(tau / f64::powi(2.0, steps), &f)).unwrap();
    let mut g = {
        let d = tau / f64::powi(2.0, steps);
        // two-point Gauss rule on the short step: exact to O(d^5)
        let (t1, t2) = (0.5 * d * (1.0 - 1.0 / 3f64.sqrt()), 0.5 * d * (1.0 + 1.0 / 3f64.sqrt()));
        let q = la::t(&cz) * &cz;
        let (e1, e2) = (la::expm(&la::scale(t1, &f)).unwrap(), la::expm(&la::scale(t2, &f)).unwrap());
        la::scale(0.5 * d, &(la::t(&e1) * &q * &e1 + la::t(&e2) * &q * &e2))
    };
    for _ in 0..steps {
        g = la::sym(&(&g + la::t(&e) * &g * &e));
        e = &e * &e;
    }
    let (vals, vecs) = la::sym_eig(&g).unwrap();
    let top = vals.last().cloned().unwrap();
    let keep: Vec<usize> = (0..nl).filter(|&i| vals[i] > 1e-15 * top).collect();
    // R'R = G / tau: the 1/tau turns the held amplitudes into L2 norms (||w||^2 = tau sum |w_j|^2)
    let r = M::from_fn(keep.len(), nl, |i, j| vecs[(j, keep[i])] * (vals[keep[i]] / tau).sqrt());
    let (ad, bw, bu) = (la::block(&e, 0, 0, n, n), la::block(&e, 0, n, n, nw), la::block(&e, 0, n + nw, n, nu));
    let ncol = n + n_fast * nw + nu;
    let mut phi = la::zeros(n, ncol);
    la::put(&mut phi, 0, 0, &la::eye(n));
    let mut rows = vec![];
    for j in 0..n_fast {
        let mut local = la::zeros(nl, ncol);
        la::put(&mut local, 0, 0, &phi);
        la::put(&mut local, n, n + j * nw, &la::eye(nw));
        la::put(&mut local, n + nw, n + n_fast * nw, &la::eye(nu));
        rows.push(&r * &local);
        let mut next = &ad * &phi;
        for (col, b) in [(n + j * nw, &bw), (n + n_fast * nw, &bu)] {
            let mut blk = next.submatrix_mut(0, col, n, b.ncols());
            blk += b;
        }
        phi = next;
    }
    let c = la::vcat(&rows.iter().collect::<Vec<_>>());
    let lifted = sdrelay::lti::GenPlant {
        a: la::block(&phi, 0, 0, n, n),
        b1: la::block(&phi, 0, n, n, n_fast * nw),
        b2: la::block(&phi, 0, n + n_fast * nw, n, nu),
        c1: la::block(&c, 0, 0, c.nrows(), n),
        d11: la::block(&c, 0, n, c.nrows(), n_fast * nw),
        d12: la::block(&c, 0, n + n_fast * nw, c.nrows(), nu),
        c2: p.c2.clone(),
        d21: la::zeros(p.n_y(), n_fast * nw),
        d22: p.d22.clone(),
    };
    hinf_norm(&lifted.close_loop(k).unwrap(), 0).unwrap().upper
}

/// Richardson limit of three re-lifted norms at n, 2n, 4n with the order estimated from them.
fn richardson(v: [f64; 3]) -> (f64, f64) {
    let (d1, d2) = (v[1] - v[0], v[2] - v[1]);
    let ratio = d1 / d2;
    (v[2] + d2 / (ratio - 1.0), ratio.log2())
}

/// The delivered FSFH controllers (N = 16): the exact norm is the limit of the held-input
/// energy liftings (each a lower bound, rising with N) for both pulses, and for the square pulse
/// also the limit of the project's own sampled-error re-liftings (`lifted_norm`, the former
/// `fine_n` estimate). For RRC the sampled-error re-liftings are not yet in their asymptotic
/// range at N <= 256: sampling z every h/N cannot resolve the post filter's 0.001 h step response
/// after each jump of u_d (and the RRC canceller's u_d jumps, its gain near Nyquist is 8), so
/// their extrapolation lands 0.2 % high; they turn down only beyond N = 256 (README).
#[test]
fn norm_of_the_delivered_controllers_is_the_limit_of_their_reliftings() {
    for pulse in [Pulse::Square, Pulse::Rrc] {
        let d = design_preset(pulse, 2000.0, &DesignOptions { fine_n: 0, ..Default::default() }).unwrap();
        let q = &d.internal_model.q;
        let p = SampledDataPlant::relay_youla_plant(&d.params, 0).unwrap();
        let sd = exact(&p, q);
        let held = [32, 64, 128, 256].map(|n| held_input_energy_norm(&p, q, n));
        for w in held.windows(2) {
            assert!(w[0] <= w[1] * (1.0 + 1e-12), "{pulse:?}: held-input norms must rise with N: {held:?}");
        }
        assert!(held[3] <= sd * (1.0 + 1e-9), "{pulse:?}: the held-input lower bound {} exceeds the exact norm {sd}", held[3]);
        let (limit, order) = richardson([held[1], held[2], held[3]]);
        // measured: 6.5e-8 (square), 2.3e-7 (RRC)
        assert!((sd - limit).abs() < 1e-6 * sd, "{pulse:?}: exact {sd} vs held-input Richardson limit {limit} (order {order:.2})");
        if pulse == Pulse::Square {
            let relifted = [64, 128, 256].map(|n| lifted_norm(&d.params, q, n, 0).unwrap());
            let (limit, order) = richardson(relifted);
            // measured: 1.5e-9
            assert!((sd - limit).abs() < 1e-8 * sd, "exact {sd} vs sampled-error Richardson limit {limit} (order {order:.2})");
        }
    }
}
