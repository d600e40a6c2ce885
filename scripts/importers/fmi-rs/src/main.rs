//! Runs one FMU through one of fmi-rs's own simulators (`sim::fmi3::cs`, `sim::fmi3::me` with
//! its forward Euler solver, `sim::fmi2::cs`) with a CSV input, and writes the outputs u_I, u_Q
//! as CSV. scripts/importers/external_importers.py compares them with FMPy.
//!
//! usage: sdrelay-fmi-rs-run MODE FMU INPUT.csv OUTPUT.csv STOP INTERVAL [EULER_STEP]
//! MODE: fmi3-cs (Event Mode and early return, fmi-rs's defaults), fmi3-cs-plain (neither),
//! fmi3-me, fmi2-cs.

// fmi-rs's simulators take the recorder as an Arc (its Recorder is not Sync; one thread here)
#![allow(clippy::arc_with_non_send_sync)]

use std::error::Error;
use std::fs::File;
use std::path::PathBuf;
use std::sync::Arc;

use fmi_rs::fmi2::builder::FMU2Builder;
use fmi_rs::fmi3::LibraryKind;
use fmi_rs::fmi3::builder::FMU3Builder;
use fmi_rs::sim::fmi2::SimulationSettings as Settings2;
use fmi_rs::sim::fmi3::SimulationSettings as Settings3;
use fmi_rs::sim::solver::ForwardEulerFactory;
use fmi_rs::sim::{fmi2, fmi3};

const OUTPUTS: [&str; 2] = ["u_I", "u_Q"];

struct Run {
    mode: String,
    fmu: PathBuf,
    input: PathBuf,
    output: PathBuf,
    stop: f64,
    interval: f64,
    euler_step: f64,
}

fn parse() -> Result<Run, Box<dyn Error>> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    if a.len() < 6 {
        return Err("usage: MODE FMU INPUT.csv OUTPUT.csv STOP INTERVAL [EULER_STEP]".into());
    }
    let interval: f64 = a[5].parse()?;
    Ok(Run {
        mode: a[0].clone(),
        fmu: a[1].clone().into(),
        input: a[2].clone().into(),
        output: a[3].clone().into(),
        stop: a[4].parse()?,
        interval,
        euler_step: a.get(6).map_or(Ok(interval), |s| s.parse())?,
    })
}

/// The positions of u_I, u_Q among the model variables' names.
fn output_indices<'a>(names: impl Iterator<Item = &'a str>) -> Result<Vec<usize>, Box<dyn Error>> {
    let names: Vec<&str> = names.collect();
    let found = OUTPUTS.iter().map(|n| names.iter().position(|v| v == n));
    Ok(found.collect::<Option<Vec<_>>>().ok_or("no u_I, u_Q")?)
}

/// fmi-rs's SimulationSettings of either FMI version (two types with these fields in common):
/// from t = 0 to `run.stop`, outputs every `run.interval`, the FMU's own tolerance and start
/// values, no logging; `extra` the version's own fields.
macro_rules! settings {
    ($ty:ident, $builder:ident, $md:ident, $run:ident, { $($extra:tt)* }) => {
        $ty {
            unzipdir: $builder.unzipdir.path().to_path_buf(),
            model_description: $md.clone(),
            start_time: 0.0,
            stop_time: $run.stop,
            logging_on: false,
            set_stop_time: true,
            output_interval: $run.interval,
            log_time_scale: false,
            tolerance: 0.0,
            set_tolerance: false,
            start_values: vec![],
            log_fmi_calls: false,
            input_file: None,
            log_file: None,
            initial_fmu_state_file: None,
            final_fmu_state_file: None,
            $($extra)*
        }
    };
}

fn fmi3_run(run: &Run) -> Result<(), Box<dyn Error>> {
    let builder = FMU3Builder::new(&run.fmu)?;
    let md = Arc::new(builder.model_description);
    let outputs = output_indices(md.modelVariables.iter().map(|v| v.name.as_str()))?;
    let input = fmi3::csv::read_csv(File::open(&run.input)?, md.clone())?;
    let event_mode = run.mode == "fmi3-cs";
    let settings = settings!(Settings3, builder, md, run, {
        library_kind: LibraryKind::Native,
        enable_dae: false,
        visible: false,
        intermediate_update: false,
        early_return_allowed: event_mode,
        event_mode_used: event_mode,
    });
    let input = Some(Arc::new(fmi3::input::StaticInput::new(input, 0.0)));
    let recorder = Arc::new(fmi3::recorder::Recorder::new(fmi3::Trajectories::new(md, outputs)));
    if run.mode == "fmi3-me" {
        let euler = ForwardEulerFactory { fixed_step_size: run.euler_step };
        fmi3::me::simulate(&settings, &euler, input, recorder.clone())?;
    } else {
        fmi3::cs::simulate(&settings, input, recorder.clone())?;
    }
    let recorder = Arc::into_inner(recorder).ok_or("recorder still shared")?;
    fmi3::csv::write_csv(&recorder.into_trajectories(), &run.output)?;
    Ok(())
}

fn fmi2_run(run: &Run) -> Result<(), Box<dyn Error>> {
    let builder = FMU2Builder::new(&run.fmu)?;
    let md = Arc::new(builder.model_description);
    let outputs = output_indices(md.modelVariables.iter().map(|v| v.name.as_str()))?;
    let input = fmi2::csv::read_csv(File::open(&run.input)?, md.clone())?;
    let settings = settings!(Settings2, builder, md, run, {
        early_return_allowed: false,
        event_mode_used: false,
    });
    let input = Some(Arc::new(fmi2::input::StaticInput::new(input, 0.0)));
    let recorder = Arc::new(fmi2::recorder::Recorder::new(fmi2::Trajectories::new(md, outputs)));
    fmi2::cs::simulate(&settings, input, recorder.clone())?;
    let recorder = Arc::into_inner(recorder).ok_or("recorder still shared")?;
    fmi2::csv::write_csv(&recorder.into_trajectories(), &run.output)?;
    Ok(())
}

fn main() -> Result<(), Box<dyn Error>> {
    let run = parse()?;
    match run.mode.as_str() {
        "fmi3-cs" | "fmi3-cs-plain" | "fmi3-me" => fmi3_run(&run),
        "fmi2-cs" => fmi2_run(&run),
        m => Err(format!("unknown mode {m}").into()),
    }
}
