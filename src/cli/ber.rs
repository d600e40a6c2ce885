//! `sdrelay ber`: one BER point of the OFDM relay, simulated exactly.

use crate::ber::{run_chunk, run_chunked, run_point, BerResult, BerSpec};
use crate::error::{Error, Result};
use crate::experiments::{canceller, with_a2, Kind, Perturb, PulseDesign};
use crate::ofdm::NoiseModel;
use crate::plant::{PathsSpec, Pulse, RelayParams};
use crate::sim::closed::Canceller;
use clap::Args;

/// The relay as it really is and the canceller that runs in it (shared by `ber` and the Python
/// `sdrelay.ber` and `sdrelay.simulate`).
#[derive(Args, Debug, Clone)]
#[command(allow_negative_numbers = true)]
pub struct LoopOpts {
    /// transmit pulse: square or rrc
    #[arg(long, default_value = "square")]
    pub pulse: Pulse,
    /// true loop-back gain a2 of the relay
    #[arg(long, default_value_t = 2000.0)]
    pub a2: f64,
    /// a2 the canceller is designed for [default: the true a2]
    #[arg(long)]
    pub design_a2: Option<f64>,
    /// loop-back paths of the relay r:L or r:L:phase_deg, comma-separated, the main one first (e.g.
    /// 0.15:1,0.03:2.5:40): the true channel and, unless --design-paths, the canceller's model;
    /// each path's gain is a1 a2 r, its carrier phase 2 pi f L unless given in degrees, any
    /// L >= 0 [default: the paper's single path 0.15:1]
    #[arg(long, value_name = "SPEC")]
    pub paths: Option<PathsSpec>,
    /// loop-back paths the canceller is designed for (same syntax) [default: --paths]
    #[arg(long, value_name = "SPEC")]
    pub design_paths: Option<PathsSpec>,
    /// the canceller: proposed (sampled-data H-inf), discrete (Q = I), none or ideal (u = v)
    #[arg(long = "canceller", value_name = "CANCELLER", default_value = "proposed")]
    pub kind: Kind,
    /// true carrier phase 2 pi f L of the main path offset from the design, in degrees (by a
    /// carrier-frequency offset: every path whose phase is 2 pi f L turns in proportion to L)
    #[arg(long, default_value_t = 0.0)]
    pub phase_deg: f64,
    /// true r of the main path [default: the preset's or --paths']
    #[arg(long)]
    pub r: Option<f64>,
    /// robust margin D of the robust canceller (and of the adaptive canceller's Q): stable for
    /// every relative channel error of modulus up to D [default: 0.1 for robust, none for adaptive]
    #[arg(long, value_name = "D")]
    pub robust: Option<f64>,
    /// time-varying true channel, piecewise constant per period h, as comma-separated items:
    /// `standard` (a2:sin:0.10:1e6, phase:ramp:20:1e6, path:0.03:2.5, a2:step:0.02:1.5e6) or
    /// `none`; `path:R:L[:PHASE_DEG]` adds a path (gain a1 a2(t) R); `QTY:sin:AMP:PERIOD`,
    /// `QTY:ramp:AMOUNT:PER`, `QTY:step:SIZE:AT` change QTY by AMP sin(2 pi t / PERIOD),
    /// AMOUNT t / PER or SIZE from t >= AT, where QTY is a2 (relative, every path), r@K
    /// (relative), phase@K (deg) or L@K (delay, h) of path K (1 = the main path, the default;
    /// numbered over --paths, then the path items); relative changes multiply, the others add;
    /// times in h (e.g. a2:sin:0.05:2e5,phase@2:ramp:90:1e6,L@2:step:0.25:5e5)
    #[arg(long, value_name = "SPEC")]
    pub drift: Option<crate::sim::scenario::Scenario>,
}

impl LoopOpts {
    /// The true relay and the canceller (designed, for `proposed`, with the default options).
    pub fn build(&self) -> Result<(RelayParams, Canceller)> {
        let (pulse, a2, kind) = (self.pulse, self.a2, self.kind);
        if !(a2.is_finite() && a2 >= 0.0) {
            return Err(Error::param("a2", format!("must be finite and >= 0, got {a2}")));
        }
        let mut designed_for = with_a2(pulse, self.design_a2.unwrap_or(a2));
        let mut truth = with_a2(pulse, a2);
        if let Some(PathsSpec(paths)) = self.design_paths.as_ref().or(self.paths.as_ref()) {
            designed_for.set_paths(paths)?;
        }
        if let Some(PathsSpec(paths)) = &self.paths {
            truth.set_paths(paths)?;
        }
        let mut truth = Perturb::Phase.apply(&truth, self.phase_deg);
        if let Some(r) = self.r {
            truth.r = r;
        }
        let k = match kind {
            Kind::Proposed => canceller(kind, &PulseDesign::new(pulse, 0)?, &designed_for)?,
            Kind::Robust => canceller(kind, &PulseDesign::robust(pulse, 0, self.robust.unwrap_or(0.1))?, &designed_for)?,
            Kind::Adaptive | Kind::Lms => return Err(Error::param("canceller", "the adaptive and LMS cancellers run in the per-sample simulation")),
            Kind::Discrete => Canceller::sample_inverse(&designed_for)?,
            Kind::NoCanceller => Canceller::Forward,
            Kind::Ideal => Canceller::Bypass,
        };
        Ok((truth, k))
    }

    /// Whether the point needs the per-sample simulation (an adaptive canceller or a drift).
    pub fn varying(&self) -> bool {
        // the ideal relay has no loop: the channel never reaches it
        matches!(self.kind, Kind::Adaptive | Kind::Lms) || self.drift.as_ref().is_some_and(|d| !d.is_static() && self.kind != Kind::Ideal)
    }

    /// The true relay at t = 0, the canceller's nominal relay and the per-sample runner.
    pub fn build_varying(&self) -> Result<(RelayParams, RelayParams, crate::adaptive::run::Runner)> {
        use crate::adaptive::run::Runner;
        let pulse = self.pulse;
        let mut designed_for = with_a2(pulse, self.design_a2.unwrap_or(self.a2));
        let mut truth = with_a2(pulse, self.a2);
        if let Some(PathsSpec(paths)) = self.design_paths.as_ref().or(self.paths.as_ref()) {
            designed_for.set_paths(paths)?;
        }
        if let Some(PathsSpec(paths)) = &self.paths {
            truth.set_paths(paths)?;
        }
        let mut truth = Perturb::Phase.apply(&truth, self.phase_deg);
        if let Some(r) = self.r {
            truth.r = r;
        }
        let q_of = |margin: Option<f64>| -> Result<crate::lti::Dss> {
            Ok(match margin {
                Some(m) if m > 0.0 => PulseDesign::robust(pulse, 0, m)?.q().clone(),
                _ => PulseDesign::new(pulse, 0)?.q().clone(),
            })
        };
        let eye =
            crate::lti::Dss { a: crate::linalg::zeros(0, 0), b: crate::linalg::zeros(0, 2), c: crate::linalg::zeros(2, 0), d: crate::linalg::eye(2) };
        let runner = match self.kind {
            Kind::Adaptive => Runner::Adaptive(q_of(self.robust)?),
            Kind::Lms => Runner::Lms,
            Kind::Proposed => Runner::Fixed { q: q_of(None)?, model: true },
            Kind::Robust => Runner::Fixed { q: q_of(Some(self.robust.unwrap_or(0.1)))?, model: true },
            Kind::Discrete => Runner::Fixed { q: eye, model: true },
            Kind::NoCanceller => Runner::Fixed { q: eye, model: false },
            Kind::Ideal => return Err(Error::param("canceller", "the ideal relay has no loop: it runs in the exact simulator, drift or not")),
        };
        Ok((truth, designed_for, runner))
    }

    /// The event-driven loop (`sdrelay.simulate`, the engine of the FMUs) with any canceller but
    /// the ideal relay and LMS (adaptive: the library's, designed Q as in `ber`, starting from
    /// the nominal single path), and with a drift scenario its true channel: the loop carries the
    /// relay's paths, then the scenario's `path:` items (the canceller does not know them), and
    /// the caller sets the gains [`Channel::at`](crate::sim::scenario::Channel::at) gives at
    /// each sampling instant n h, held over the period (the per-sample simulation's rule).
    /// Delay changes (`L@K`) are refused: the event loop's transport delays are fixed.
    pub fn event_loop(&self) -> Result<(crate::sim::events::EventLoop, Option<crate::sim::scenario::Channel>)> {
        let drift = self.drift.as_ref().filter(|d| !d.is_static());
        if drift.is_some_and(|d| d.moves_delays()) {
            return Err(Error::param(
                "drift",
                format!(
                    "scenario `{}` moves a delay (L@K): the event-driven loop keeps its delays; run it in `ber` (the per-sample simulation)",
                    drift.map_or("", |d| d.spec.as_str())
                ),
            ));
        }
        let (truth, k) = match self.kind {
            Kind::Adaptive => {
                let (truth, nominal, runner) = self.build_varying()?;
                let crate::adaptive::run::Runner::Adaptive(q) = runner else { unreachable!("the adaptive kind builds the adaptive runner") };
                (truth, Canceller::Adaptive(Box::new(crate::adaptive::runtime::adaptive_canceller(&q, &nominal)?)))
            }
            Kind::Lms => return Err(Error::param("canceller", "the LMS baseline runs in `ber` only")),
            _ => self.build()?,
        };
        let Some(drift) = drift else { return Ok((crate::sim::events::EventLoop::new(&truth, Some(k), 0.0, false)?, None)) };
        let channel = drift.bind(&truth)?;
        let mut with_paths = truth.clone();
        with_paths.extra_paths.extend(drift.extra_paths.iter().cloned());
        Ok((crate::sim::events::EventLoop::new(&with_paths, Some(k), 0.0, false)?, Some(channel)))
    }
}

#[derive(Args, Debug, Clone)]
#[command(allow_negative_numbers = true)]
pub struct BerArgs {
    #[command(flatten)]
    pub relay: LoopOpts,
    /// Eb/N0 in dB
    #[arg(long, default_value_t = 2.0)]
    pub ebn0: f64,
    /// BPSK symbols (= bits), rounded up to whole OFDM blocks of 64
    #[arg(long, default_value_t = 57600)]
    pub symbols: usize,
    /// seed of the bit and noise streams
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// stream id of the point (points of one study use distinct ids)
    #[arg(long, default_value_t = 0)]
    pub stream: u64,
    /// split the point into chunks of S symbols (a multiple of 64), each an independent run on a
    /// stream derived from (stream, chunk index), merged into one count and interval
    #[arg(long, value_name = "S")]
    pub chunk_symbols: Option<usize>,
    /// run only chunk I of the chunked point (what one worker of a sweep does)
    #[arg(long, value_name = "I", requires = "chunk_symbols")]
    pub chunk: Option<u64>,
    /// noise at the antenna: bandlimited, wideband or wideband:K (K times the sampler's Nyquist band)
    #[arg(long, default_value = "bandlimited")]
    pub noise: NoiseModel,
    /// terminal timing offset, in h
    #[arg(long, default_value_t = 0.0)]
    pub rx_delay: f64,
    /// base station symbol clock relative to the relay's sampler, in h, in [0, 1)
    #[arg(long, default_value_t = 0.0)]
    pub offset: f64,
    /// terminal integrate-and-dump bins a period [default: 1 for square, 4 for rrc]
    #[arg(long)]
    pub rx_bins: Option<usize>,
    /// print the result as JSON
    #[arg(long)]
    pub json: bool,
}

impl BerArgs {
    /// Designs (or builds) the canceller and simulates the point.
    pub fn point(&self) -> Result<BerResult> {
        let (truth, k) = self.relay.build()?;
        self.point_in(&truth, &k)
    }

    /// The point in a loop built before (by [`LoopOpts::build`] of `self.relay`; the Python
    /// bindings keep it across calls).
    pub fn point_in(&self, truth: &RelayParams, k: &Canceller) -> Result<BerResult> {
        let mut spec = BerSpec::new(self.relay.pulse, self.ebn0, self.symbols, self.seed);
        spec.noise = self.noise;
        spec.rx_delay = self.rx_delay;
        spec.offset = self.offset;
        spec.rx_per_period = self.rx_bins;
        spec.stream = self.stream;
        let mut res = match (self.chunk_symbols, self.chunk) {
            (None, _) => run_point(truth, k, &spec)?,
            (Some(cs), None) => run_chunked(truth, k, &spec, cs)?,
            (Some(cs), Some(i)) => run_chunk(truth, k, &spec, cs, i)?,
        };
        res.canceller = self.relay.kind.label().into();
        Ok(res)
    }
}

impl BerArgs {
    fn spec(&self) -> BerSpec {
        let mut spec = BerSpec::new(self.relay.pulse, self.ebn0, self.symbols, self.seed);
        spec.noise = self.noise;
        spec.rx_delay = self.rx_delay;
        spec.offset = self.offset;
        spec.rx_per_period = self.rx_bins;
        spec
    }

    /// The point in the per-sample simulation (adaptive cancellers, drifting channels).
    pub fn point_varying(&self) -> Result<crate::adaptive::run::VaryingResult> {
        let (truth, nominal, runner) = self.relay.build_varying()?;
        let opts = crate::adaptive::run::VaryingOptions {
            drift: self.relay.drift.clone().unwrap_or_else(crate::sim::scenario::Scenario::none),
            ..Default::default()
        };
        let mut res = crate::adaptive::run::run_point_varying(&truth, &nominal, &runner, &self.spec(), &opts)?;
        res.base.canceller = self.relay.kind.label().into();
        Ok(res)
    }
}

pub fn run(args: &BerArgs) -> Result<()> {
    if args.relay.varying() {
        let t = std::time::Instant::now();
        let res = args.point_varying()?;
        let ms = t.elapsed().as_secs_f64() * 1e3;
        if args.json {
            println!("{}", serde_json::to_string(&res).map_err(|e| Error::Io(e.to_string()))?);
        } else {
            let b = &res.base;
            println!(
                "pulse {} noise {} Eb/N0 {} dB, a2 {} at t = 0, drift {}, canceller: {}",
                b.pulse, b.noise, args.ebn0, args.relay.a2, res.drift, b.canceller
            );
            match (b.ber, b.ci95) {
                (Some(x), Some(c)) => println!(
                    "BER {x:.4e}  95% CI [{:.4e}, {:.4e}]  ({} errors / {} bits after {:.0e} h)  ideal {:.4e}",
                    c[0], c[1], b.errors, b.bits, res.counted_from_h, b.ideal
                ),
                _ => println!("DIVERGED: {}", b.divergence.clone().unwrap_or_default()),
            }
            println!(
                "max frozen spectral radius {:.4} ({} evaluations >= 1), tracking error {}, guard events {}, periods at reduced gain {}",
                res.max_frozen_spectral_radius,
                res.frozen_unstable,
                res.tracking_error.map_or("-".into(), |e| format!("{e:.3e}")),
                res.guard_events,
                res.reduced_gain_periods
            );
            println!("time {ms:.1} ms");
        }
        return Ok(());
    }
    let t = std::time::Instant::now();
    let res = args.point()?;
    let ms = t.elapsed().as_secs_f64() * 1e3;
    if args.json {
        println!("{}", res.to_json());
    } else {
        println!(
            "pulse {} noise {} Eb/N0 {} dB, true a2 {} (canceller: {} designed for a2 {})",
            res.pulse,
            res.noise,
            args.ebn0,
            args.relay.a2,
            args.relay.kind.label(),
            args.relay.design_a2.unwrap_or(args.relay.a2)
        );
        println!("spectral radius {:.6}", res.spectral_radius);
        match (res.ber, res.ci95) {
            (Some(b), Some(c)) => {
                println!("BER {b:.4e}  95% CI [{:.4e}, {:.4e}]  ({} errors / {} bits)  ideal {:.4e}", c[0], c[1], res.errors, res.bits, res.ideal)
            }
            _ => println!("DIVERGED: {}", res.divergence.clone().unwrap_or_default()),
        }
        println!("time {ms:.1} ms");
    }
    Ok(())
}
