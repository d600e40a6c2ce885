//! `sdrelay design`: synthesise and verify the canceller, print or save it.

use crate::design::{design_for_pulse, Design, DesignOptions, Method};
use crate::error::{Error, Result};
use crate::plant::{PathsSpec, Pulse, RelayParams};
use clap::Args;
use std::fmt::Write;
use std::path::PathBuf;

/// The design problem: pulse, loop-back gain and the synthesis settings (shared by `design`,
/// `plant` and the Python `sdrelay.design`).
#[derive(Args, Debug, Clone)]
#[command(allow_negative_numbers = true)]
pub struct DesignOpts {
    /// transmit pulse: square or rrc
    #[arg(long, default_value = "square")]
    pub pulse: Pulse,
    /// loop-back gain a2 of the relay the canceller is designed for
    #[arg(long, default_value_t = 2000.0)]
    pub a2: f64,
    /// loop-back paths r:L or r:L:phase_deg, comma-separated, the main one first (e.g.
    /// 0.15:1,0.03:2.5:40); each path's gain is a1 a2 r, its carrier phase 2 pi f L unless
    /// given in degrees; every L on the grid h/N [default: the paper's single path 0.15:1]
    #[arg(long, value_name = "SPEC")]
    pub paths: Option<PathsSpec>,
    /// FSFH lifting factor N (fast steps a period)
    #[arg(long, default_value_t = DesignOptions::default().n)]
    pub n: usize,
    /// reference delay m in periods: the error is v(t - m h) - u(t)
    #[arg(long, default_value_t = DesignOptions::default().m)]
    pub m: usize,
    /// fictitious measurement-noise level regularising D21 = 0, in (0, 1]
    #[arg(long, default_value_t = DesignOptions::default().eps)]
    pub eps: f64,
    /// relative tolerance of the gamma iteration, in [1e-12, 0.1]
    #[arg(long, default_value_t = DesignOptions::default().tol)]
    pub tol: f64,
    /// synthesis method: fsfh (FSFH lifting with N fast steps, the paper's) or exact (the optimal
    /// sampled-data canceller, no lifting approximation; needs m = 0)
    #[arg(long, default_value = "fsfh")]
    pub method: Method,
    /// lifting factor of an FSFH re-lifting of the designed loop, a cross-check of the exact
    /// sampled-data norm reported as sampled_data_hinf (0: skip)
    #[arg(long, default_value_t = DesignOptions::default().fine_n)]
    pub fine_n: usize,
    /// robust design: stable for every relative loop-back channel error (complex) of modulus up
    /// to D, in [0, 1) (0: the nominal design); the JSON adds what it achieved (`robust`)
    #[arg(long, value_name = "D", default_value_t = 0.0)]
    pub robust: f64,
    /// computational delay in time, in [0, h], a whole multiple of h/N: the canceller's sample
    /// of n h is held from n h + delay on (e.g. a co-simulation master's communication step);
    /// the internal model is designed for it, the relay output is the undelayed one delayed
    #[arg(long, value_name = "T", default_value_t = 0.0)]
    pub delay: f64,
}

impl DesignOpts {
    pub fn options(&self) -> DesignOptions {
        DesignOptions {
            n: self.n,
            m: self.m,
            eps: self.eps,
            tol: self.tol,
            fine_n: self.fine_n,
            method: self.method,
            robust: self.robust,
            delay: self.delay,
            ..DesignOptions::default()
        }
    }
    /// The relay the canceller is designed for: the pulse's preset with a2 and the paths.
    pub fn params(&self) -> Result<RelayParams> {
        let mut p = RelayParams::preset(self.pulse);
        p.a2 = self.a2;
        if let Some(PathsSpec(paths)) = &self.paths {
            p.set_paths(paths)?;
        }
        Ok(p)
    }
    pub fn design(&self) -> Result<Design> {
        design_for_pulse(&self.params()?, self.pulse, &self.options())
    }
}

#[derive(Args, Debug)]
pub struct DesignArgs {
    #[command(flatten)]
    pub design: DesignOpts,
    /// print the design record as JSON
    #[arg(long)]
    pub json: bool,
    /// write the design record (JSON) to FILE
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

pub fn run(args: &DesignArgs) -> Result<()> {
    let (pulse, a2, opts) = (args.design.pulse, args.design.a2, args.design.options());
    let d = args.design.design()?;
    let rec = d.record();
    if let Some(path) = &args.out {
        rec.save(path)?;
    }
    if args.json {
        super::emit(&format!("{}\n", serde_json::to_string(&rec).map_err(|e| Error::Io(e.to_string()))?));
    } else {
        let mut out_text = String::new();
        writeln!(out_text, "pulse {} method {} N {} m {} a2 {} eps {:.1e}", pulse.name(), opts.method.name(), opts.n, opts.m, a2, opts.eps).ok();
        writeln!(out_text, "gamma                 {:.9}  (infeasible below {:.9})", rec.gamma, rec.gamma_infeasible).ok();
        writeln!(out_text, "closed-loop H-inf     {:.9}  (verified <= gamma (1 + {:.0e}))", rec.closed_loop_hinf, opts.tol).ok();
        match rec.sampled_data_hinf {
            Some(v) => writeln!(out_text, "sampled-data H-inf    {v:.9}  (exact, continuous w and z, to {:.0e})", opts.tol),
            None => writeln!(out_text, "sampled-data H-inf    not computed (the exact method does not treat m > 0)"),
        }
        .ok();
        if let Some(f) = rec.fine_lifting_hinf {
            writeln!(out_text, "re-lifted N={:<4}      {f:.9}  (FSFH estimate of the sampled-data norm)", opts.fine_n).ok();
        }
        writeln!(out_text, "spectral radius       {:.6}", rec.spectral_radius).ok();
        writeln!(
            out_text,
            "controller order      {} (internal-model form: Q {} + loop-back model {})",
            rec.order,
            d.internal_model.q.order(),
            d.internal_model.g22.order()
        )
        .ok();
        writeln!(out_text, "iterations            {}", rec.iterations).ok();
        if let Some(t) = &rec.time_ms {
            writeln!(
                out_text,
                "time                  {:.1} ms (iteration {:.1}, verification {:.1}, sampled-data norm {:.1}, re-lifting {:.1})",
                t.total, t.iteration, t.verification, t.sampled_data, t.fine_lifting
            )
            .ok();
        }
        if let Some(path) = &args.out {
            writeln!(out_text, "written               {}", path.display()).ok();
        }
        super::emit(&out_text);
    }
    Ok(())
}
