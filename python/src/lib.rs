//! The Python extension module `sdrelay._sdrelay`; the package around it is python/sdrelay.
//!
//! Keyword arguments arrive as the command line they stand for (`n=8` as `--n 8`) and are
//! parsed by the CLI's own clap structs (`sdrelay::cli`): every flag is a keyword with the same
//! default and the same checks, and a flag added to the CLI is a keyword here without new code.
//! Results travel as the CLI's JSON (the same serializer, so the same numbers bit for bit) or,
//! for time series, as raw f64 buffers. The GIL is released while the library computes.

use clap::error::{ContextKind, ContextValue};
use clap::{Args, Command, FromArgMatches};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::PyBytes;
use sdrelay::cli::ber::{BerArgs, LoopOpts};
use sdrelay::cli::design::DesignOpts;
use sdrelay::experiments::{stable_range as range_of, Kind, Perturb, PulseDesign};
use sdrelay::plant::{Pulse, RelayParams};
use sdrelay::sim::closed::Canceller;
use std::collections::HashMap;
use std::sync::{Arc, LazyLock, Mutex};

enum Failure {
    Cli(clap::Error),
    Lib(sdrelay::Error),
}

impl From<clap::Error> for Failure {
    fn from(e: clap::Error) -> Self {
        Failure::Cli(e)
    }
}
impl From<sdrelay::Error> for Failure {
    fn from(e: sdrelay::Error) -> Self {
        Failure::Lib(e)
    }
}

/// The exception for a failure, built by `sdrelay.errors` (its classes live in Python).
fn to_py(py: Python<'_>, f: Failure) -> PyErr {
    let build = || -> PyResult<PyErr> {
        let errors = py.import("sdrelay.errors")?;
        let exc = match f {
            Failure::Cli(e) => {
                let arg = match e.get(ContextKind::InvalidArg) {
                    Some(ContextValue::String(s)) => Some(s.clone()),
                    _ => None,
                };
                let text = e.render().to_string();
                // the message without clap's usage lines: everything before the first blank line
                let line = text.lines().take_while(|l| !l.trim().is_empty()).map(str::trim).collect::<Vec<_>>().join(" ");
                let line = line.trim_start_matches("error: ").to_string();
                errors.call_method1("_from_cli", (format!("{:?}", e.kind()), arg, line))?
            }
            Failure::Lib(e) => {
                let (kind, name) = match &e {
                    sdrelay::Error::InvalidParameter { name, .. } => ("parameter", Some(name.clone())),
                    sdrelay::Error::Numerical(_) => ("numerical", None),
                    sdrelay::Error::Infeasible(_) => ("infeasible", None),
                    sdrelay::Error::Io(_) => ("io", None),
                };
                errors.call_method1("_from_lib", (kind, name, e.to_string()))?
            }
        };
        Ok(PyErr::from_value(exc))
    };
    build().unwrap_or_else(|e| PyRuntimeError::new_err(format!("sdrelay: cannot build the exception: {e}")))
}

fn parse<T: Args + FromArgMatches>(name: &'static str, argv: Vec<String>) -> Result<T, Failure> {
    let cmd = T::augment_args(Command::new(name).no_binary_name(true));
    Ok(T::from_arg_matches(&cmd.try_get_matches_from(argv)?)?)
}

fn command_of(name: &str) -> PyResult<Command> {
    let c = Command::new("sdrelay");
    Ok(match name {
        "design" => DesignOpts::augment_args(c),
        "ber" => BerArgs::augment_args(c),
        "loop" => LoopOpts::augment_args(c),
        _ => return Err(PyRuntimeError::new_err(format!("no keyword set `{name}`"))),
    })
}

/// One keyword: (name, takes a value, default, help).
type Keyword = (String, bool, Option<String>, String);

/// The keywords of a function, from the clap definition.
#[pyfunction]
fn keywords(name: &str) -> PyResult<Vec<Keyword>> {
    let cmd = command_of(name)?;
    Ok(cmd
        .get_arguments()
        .filter_map(|a| {
            let long = a.get_long()?;
            let default = a.get_default_values().first().map(|v| v.to_string_lossy().into_owned());
            Some((long.replace('-', "_"), a.get_action().takes_values(), default, a.get_help().map(|h| h.to_string()).unwrap_or_default()))
        })
        .collect())
}

/// The design record (the JSON of `sdrelay design --json`).
#[pyfunction]
fn design(py: Python<'_>, argv: Vec<String>) -> PyResult<String> {
    let run = || -> Result<String, Failure> {
        let opts: DesignOpts = parse("design", argv)?;
        let rec = opts.design()?.record();
        Ok(serde_json::to_string(&rec).expect("plain data serialises"))
    };
    py.detach(run).map_err(|f| to_py(py, f))
}

type Loop = Arc<(RelayParams, Canceller)>;

/// Loops built by earlier calls (a design each for `proposed`), by their options: a sweep's
/// chunks of one point design once a process.
static LOOPS: LazyLock<Mutex<HashMap<String, Loop>>> = LazyLock::new(|| Mutex::new(HashMap::new()));

fn loop_of(opts: &LoopOpts) -> Result<Loop, Failure> {
    let key = format!("{opts:?}");
    if let Some(l) = LOOPS.lock().expect("no panic holds the lock").get(&key) {
        return Ok(l.clone());
    }
    let l = Arc::new(opts.build()?);
    let mut cache = LOOPS.lock().expect("no panic holds the lock");
    if cache.len() >= 64 {
        cache.clear();
    }
    cache.insert(key, l.clone());
    Ok(l)
}

/// One BER point (the JSON of `sdrelay ber --json`).
#[pyfunction]
fn ber(py: Python<'_>, argv: Vec<String>) -> PyResult<String> {
    let run = || -> Result<String, Failure> {
        let args: BerArgs = parse("ber", argv)?;
        if args.relay.varying() {
            // adaptive cancellers and drifting channels: the per-sample simulation, as the CLI
            let res = args.point_varying()?;
            return Ok(serde_json::to_string(&res).map_err(|e| sdrelay::Error::Io(e.to_string()))?);
        }
        let l = loop_of(&args.relay)?;
        Ok(args.point_in(&l.0, &l.1)?.to_json())
    };
    py.detach(run).map_err(|f| to_py(py, f))
}

/// Merges chunk results (JSON each) of one point into one, as `sdrelay ber --chunk-symbols` does.
#[pyfunction]
fn merge_chunks(py: Python<'_>, chunks: Vec<String>) -> PyResult<String> {
    let parts: Vec<sdrelay::ber::BerResult> = chunks
        .iter()
        .map(|c| serde_json::from_str(c).map_err(|e| sdrelay::Error::param("chunks", format!("not a BER result: {e}"))))
        .collect::<Result<_, _>>()
        .map_err(|e| to_py(py, e.into()))?;
    sdrelay::ber::merge_chunks(&parts).map(|m| m.to_json()).map_err(|e| to_py(py, e.into()))
}

/// The exact loop driven by `v` (interleaved I, Q samples, each held for `dt`): per sample
/// [v, u, y, z, u_d] (10 f64) taken at the sample's instant, after the events due there.
#[pyfunction]
#[pyo3(signature = (argv, v, dt, channel=None))]
fn simulate<'py>(py: Python<'py>, argv: Vec<String>, v: &[u8], dt: f64, channel: Option<&[u8]>) -> PyResult<Bound<'py, PyBytes>> {
    let floats = |b: &[u8]| -> Vec<f64> { b.chunks_exact(8).map(|b| f64::from_ne_bytes(b.try_into().expect("8 bytes"))).collect() };
    let v = floats(v);
    let channel = channel.map(floats);
    let run = || -> Result<Vec<u8>, Failure> {
        let opts: LoopOpts = parse("simulate", argv)?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(sdrelay::Error::param("dt", format!("must be finite and > 0, got {dt}")).into());
        }
        if channel.as_ref().is_some_and(|c| c.len() != v.len()) {
            return Err(sdrelay::Error::param("channel", "needs one (gain scale, phase deg) pair per input sample").into());
        }
        let drifting = opts.drift.as_ref().is_some_and(|d| !d.is_static());
        if channel.is_some() && drifting {
            return Err(sdrelay::Error::param("channel", "give a drift scenario or a channel, not both").into());
        }
        if (channel.is_some() || drifting) && ((1.0 / dt).round() * dt - 1.0).abs() > 1e-12 {
            return Err(sdrelay::Error::param(
                "dt",
                format!("with a drift the input samples must fall on the sampling instants (dt = h / k), got {dt}"),
            )
            .into());
        }
        let (mut sim, scenario) = opts.event_loop()?;
        let mut now = vec![sdrelay::sim::scenario::PathNow { gain: [[0.0; 2]; 2], delay: 0.0 }; scenario.as_ref().map_or(0, |c| c.len())];
        let mut out = Vec::with_capacity(v.len() / 2 * 10 * 8);
        for (k, vk) in v.chunks_exact(2).enumerate() {
            let (t, vk) = (k as f64 * dt, [vk[0], vk[1]]);
            if let Some(ts) = sim.next_sample().filter(|&ts| sim.is_due(ts, t)) {
                // the channel given with this input sample holds from this instant on
                if let Some(ch) = &channel {
                    let (scale, deg) = (ch[2 * k], ch[2 * k + 1]);
                    if !(scale.is_finite() && scale >= 0.0 && deg.is_finite()) {
                        return Err(sdrelay::Error::param(
                            "channel",
                            format!("sample {k}: gain scale {scale} and phase {deg} deg must be finite, the scale >= 0"),
                        )
                        .into());
                    }
                    let gains = sim.params.drifted_path_gains(scale, deg);
                    sim.set_path_gains(&gains)?;
                }
                // the scenario's channel at this instant (t in h), held over the period
                if let Some(c) = &scenario {
                    c.at(ts / sim.params.h, &mut now);
                    let gains: Vec<_> = now.iter().map(|p| sdrelay::linalg::from_rows(&[p.gain[0].to_vec(), p.gain[1].to_vec()])).collect();
                    sim.set_path_gains(&gains)?;
                }
            }
            sim.process_due(t, vk)?;
            let (u, y, ud) = (sim.u(), sim.y(vk), sim.held());
            for x in [vk[0], vk[1], u[0], u[1], y[0], y[1], vk[0] - u[0], vk[1] - u[1], ud[0], ud[1]] {
                out.extend_from_slice(&x.to_ne_bytes());
            }
            sim.advance(t, (k + 1) as f64 * dt, vk)?;
        }
        Ok(out)
    };
    let out = py.detach(run).map_err(|f| to_py(py, f))?;
    Ok(PyBytes::new(py, &out))
}

/// The exact stable range of one true parameter (JSON of `experiments::StableRange`).
#[pyfunction]
fn stable_range(py: Python<'_>, pulse: &str, canceller: &str, parameter: &str) -> PyResult<String> {
    let (pulse, canceller, parameter) = (pulse.to_string(), canceller.to_string(), parameter.to_string());
    let run = || -> Result<String, Failure> {
        let pulse: Pulse = pulse.parse()?;
        let kind: Kind = canceller.parse()?;
        let which = match parameter.as_str() {
            "a2" => Perturb::A2,
            "r" => Perturb::R,
            "phase" | "phase_deg" => Perturb::Phase,
            "delay" | "l" | "L" => Perturb::Delay,
            _ => return Err(sdrelay::Error::param("parameter", format!("unknown parameter `{parameter}`; expected a2, r, phase or delay")).into()),
        };
        let r = range_of(pulse, kind, &PulseDesign::new(pulse, 0)?, which)?;
        Ok(serde_json::to_string(&r).expect("plain data serialises"))
    };
    py.detach(run).map_err(|f| to_py(py, f))
}

#[pymodule]
fn _sdrelay(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(keywords, m)?)?;
    m.add_function(wrap_pyfunction!(design, m)?)?;
    m.add_function(wrap_pyfunction!(ber, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(merge_chunks, m)?)?;
    m.add_function(wrap_pyfunction!(stable_range, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
