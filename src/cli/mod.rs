//! Command-line front end on `clap` (derive): one Args struct per command, option groups shared
//! by several commands flattened in (`design::DesignOpts` serves `design` and `plant`). A new
//! flag is one documented field; its default lives in the attribute, taken from the library's own
//! defaults where it has them. The library still validates every value (errors name the parameter).
//!
//! The Python bindings parse their keyword arguments with these same structs, so a flag added
//! here is a keyword argument there.

pub mod ber;
pub mod convergence;
pub mod design;
pub mod paper;
pub mod plant;

use crate::error::Result;
use clap::{Args, CommandFactory, Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "sdrelay",
    version,
    about = "Sampled-data H-infinity loop-back interference cancellation for OFDM full-duplex relays",
    arg_required_else_help = true
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Design the canceller (FSFH lifting, verified gamma iteration); print or save it
    Design(design::DesignArgs),
    /// One BER point of the OFDM relay, simulated exactly
    Ber(ber::BerArgs),
    /// The whole BER study (figures, CSV files, stable ranges, summary) into a folder
    Paper(paper::PaperArgs),
    /// FSFH gamma and the exact norm of each FSFH canceller for N = 2..256 against the exact
    /// optimum, both pulses (CSV, figure, fitted rates) into a folder
    Convergence(convergence::ConvergenceArgs),
    /// Build every FMU as `target/fmu/<ModelIdentifier>.fmu`
    Fmu(FmuArgs),
    /// Print the lifted, regularised generalized plant as JSON (same options as design)
    Plant(plant::PlantArgs),
    /// Print a shell completion script (e.g. `sdrelay completions bash > /etc/bash_completion.d/sdrelay`)
    Completions(CompletionsArgs),
}

#[derive(Args, Debug)]
pub struct FmuArgs {
    /// output folder [default: the `fmu` folder beside the executable's folder]
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// the FMI 3.0 binary packed into each FMU [default: built by cargo as
    /// target/fmu-release/libsdrelay_fmi3.so]
    #[arg(long, value_name = "PATH", requires = "lib2")]
    pub lib: Option<PathBuf>,
    /// the FMI 2.0 binary packed into each FMI 2.0 FMU [default: built by cargo as
    /// target/fmu-release/libsdrelay_fmi2.so]
    #[arg(long, value_name = "PATH", requires = "lib")]
    pub lib2: Option<PathBuf>,
    /// prebuilt binaries, one directory per platform named by its FMI 3.0 platform tuple
    /// (x86_64-linux, aarch64-linux, x86_64-windows, x86_64-darwin, aarch64-darwin), each
    /// holding both libraries under cargo's names (libsdrelay_fmi3.so, sdrelay_fmi3.dll,
    /// libsdrelay_fmi3.dylib and the fmi2 ones): packed into multi-platform FMUs
    #[arg(long, value_name = "DIR", num_args = 1.., conflicts_with_all = ["lib", "lib2"])]
    pub binaries: Vec<PathBuf>,
}

#[derive(Args, Debug)]
pub struct CompletionsArgs {
    /// the shell to complete for
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
}

/// Writes command output to stdout; a closed pipe (`sdrelay ... | head`) is not an error.
pub fn emit(text: &str) {
    use std::io::Write;
    let _ = std::io::stdout().lock().write_all(text.as_bytes());
}

/// Runs one parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Design(a) => design::run(&a),
        Command::Ber(a) => ber::run(&a),
        Command::Paper(a) => paper::run(&a),
        Command::Convergence(a) => convergence::run(&a),
        Command::Plant(a) => plant::run(&a),
        Command::Fmu(a) => crate::fmu::package::main(a.out, a.lib, a.lib2, &a.binaries).map_err(crate::Error::Io),
        Command::Completions(a) => {
            let mut text = Vec::new();
            clap_complete::generate(a.shell, &mut Cli::command(), "sdrelay", &mut text);
            emit(&String::from_utf8_lossy(&text));
            Ok(())
        }
    }
}
