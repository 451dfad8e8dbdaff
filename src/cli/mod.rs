//! The `cmws` command line: global options, logging, thread pool, and one module per
//! subcommand. Exit codes: 0 success, 2 bad input (design file, arguments), 1 anything else.

mod args;
mod atmosphere;
mod closed_loop;
mod convergence_map;
mod design;
mod dm;
mod error;
mod ncpa;
mod paper;
mod progress;
mod realtime;
mod reduce;
mod response_curve;
mod simulate;
mod stream;

pub use error::{CliError, CliResult, UsageError};

use clap::{ArgAction, Parser, Subcommand};

/// Simulator and data-reduction pipeline for the coronagraphic Modal Wavefront Sensor.
#[derive(Debug, Parser)]
#[command(name = "cmws", version, about, propagate_version = true)]
pub struct Cli {
    /// More log output (-v info, -vv debug, -vvv trace).
    #[arg(short, long, action = ArgAction::Count, global = true)]
    verbose: u8,
    /// Only errors.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    /// Hide progress bars.
    #[arg(long, global = true)]
    no_progress: bool,
    /// Worker threads (default: all cores).
    #[arg(long, global = true, value_name = "N")]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Build and inspect sensor designs.
    Design(design::DesignArgs),
    /// Calibrated response of every sensed mode while one mode is aberrated (paper Fig. 2).
    ResponseCurve(response_curve::ResponseCurveArgs),
    /// Idealised closed loop with a perfect deformable mirror (paper Fig. 5).
    ClosedLoop(closed_loop::ClosedLoopArgs),
    /// Closed loops over a grid of initial amplitudes and gains (paper Fig. 6).
    ConvergenceMap(convergence_map::ConvergenceMapArgs),
    /// Close the loop on a scenario's science frames: open, closed and oracle runs on one
    /// seed, the dark hole before and after.
    Ncpa(ncpa::NcpaArgs),
    /// Write a synthetic frame archive (FITS and/or MCAP) with truth from a scenario.
    Simulate(simulate::SimulateArgs),
    /// Noll (1976) Kolmogorov variances and residuals, computed from the theory.
    Noll(atmosphere::NollArgs),
    /// Phase-screen statistics.
    Atmosphere(atmosphere::AtmosphereArgs),
    /// Reduce a frame archive with a pipeline file (paper Sec. 4).
    Reduce(reduce::ReduceArgs),
    /// Empirical response matrix from a lab-calibration archive.
    Calibrate(reduce::CalibrateArgs),
    /// One self-contained HTML page (and a Markdown summary) of a reduction's products.
    Report(reduce::ReportArgs),
    /// Combine the shards of a reduction (`reduce --shard i/n`) into one set of tables.
    Merge(reduce::MergeArgs),
    /// Regenerate the paper's simulated figures (2-6) with an index of paper vs cmws.
    Paper(paper::PaperArgs),
    /// Apply a pipeline's per-frame stages to frames as they arrive (a shared-memory stream, a growing MCAP file, a directory of FITS files).
    Stream(stream::StreamArgs),
    /// A deformable mirror for a loop through the streams: integrates the coefficients
    /// `cmws stream` posts and posts the commands `cmws simulate --dm` applies.
    Dm(dm::DmArgs),
}

/// Shared options handed to every subcommand.
pub struct Context {
    pub progress: bool,
}

/// Parses the command line, runs it and returns the process exit code.
pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return parse_error(&e),
    };
    setup_logging(cli.verbose, cli.quiet);
    if let Some(n) = cli.threads {
        if n == 0 {
            eprintln!("Error: --threads must be at least 1");
            return 2;
        }
        if let Err(e) = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
        {
            eprintln!("Error: cannot start {n} threads: {e}");
            return 1;
        }
    }
    let ctx = Context {
        progress: !cli.no_progress && !cli.quiet,
    };
    let started = std::time::Instant::now();
    let result = match cli.command {
        Command::Design(a) => design::run(a, &ctx),
        Command::ResponseCurve(a) => response_curve::run(a, &ctx),
        Command::ClosedLoop(a) => closed_loop::run(a, &ctx),
        Command::ConvergenceMap(a) => convergence_map::run(a, &ctx),
        Command::Paper(a) => paper::run(a, &ctx),
        Command::Reduce(a) => reduce::run(a, &ctx),
        Command::Calibrate(a) => reduce::calibrate(a, &ctx),
        Command::Merge(a) => reduce::merge(a),
        Command::Report(a) => reduce::report(a),
        Command::Simulate(a) => simulate::run(a, &ctx),
        Command::Ncpa(a) => ncpa::run(a, &ctx),
        Command::Stream(a) => stream::run(a, &ctx),
        Command::Dm(a) => dm::run(a, &ctx),
        Command::Noll(a) => atmosphere::noll(a),
        Command::Atmosphere(a) => atmosphere::atmosphere(a),
    };
    match result {
        Ok(()) => {
            log::info!("done in {:.2} s", started.elapsed().as_secs_f64());
            0
        }
        Err(e) => {
            eprintln!("Error: {}", e.message());
            e.exit_code()
        }
    }
}

/// Shows clap's message (help and version too) and, for a `reduce` or `calibrate` whose
/// arguments are mixed up, the form they take; returns the exit code (2 for a mistake).
fn parse_error(e: &clap::Error) -> i32 {
    use clap::error::ErrorKind;
    let _ = e.print();
    let reducing = std::env::args().any(|a| a == "reduce" || a == "calibrate");
    if reducing
        && matches!(
            e.kind(),
            ErrorKind::UnknownArgument | ErrorKind::MissingRequiredArgument
        )
    {
        eprintln!(
            "hint: the form is `cmws reduce PIPELINE.toml --input ARCHIVE... --out DIR`: the \
             pipeline file comes first, --input takes every path after it up to the next \
             option, and a --set value is joined with `=` (--set LABEL.KEY=VALUE)"
        );
    }
    e.exit_code()
}

fn setup_logging(verbose: u8, quiet: bool) {
    let level = match (quiet, verbose) {
        (true, _) => log::LevelFilter::Error,
        (false, 0) => log::LevelFilter::Warn,
        (false, 1) => log::LevelFilter::Info,
        (false, 2) => log::LevelFilter::Debug,
        _ => log::LevelFilter::Trace,
    };
    let shown = env_logger::Builder::new()
        .filter_level(level)
        .parse_env("CMWS_LOG")
        .format_timestamp(None)
        // a user reads `[WARN ] ...`, not the module that said it (CMWS_LOG keeps filtering)
        .format_target(false)
        .build();
    let max = shown.filter().max(log::LevelFilter::Warn);
    if log::set_boxed_logger(Box::new(Recording(shown))).is_ok() {
        log::set_max_level(max);
    }
}

/// The terminal's logger, which also keeps every warning (shown or, with `--quiet`, not)
/// for the products' processing logs.
struct Recording(env_logger::Logger);

impl log::Log for Recording {
    fn enabled(&self, m: &log::Metadata) -> bool {
        m.level() <= log::Level::Warn || self.0.enabled(m)
    }

    fn log(&self, r: &log::Record) {
        if r.level() <= log::Level::Warn {
            crate::io::runlog::record_warning(r.args().to_string());
        }
        if self.0.matches(r) {
            self.0.log(r);
        }
    }

    fn flush(&self) {
        self.0.flush();
    }
}
