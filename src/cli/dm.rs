//! `cmws dm --from shm:MODES --to shm:DM --gain G [--every N] [--leak L] [--commands N]`: the
//! deformable mirror of a loop through the streams.

use super::realtime::RealTimeArgs;
use super::stream::{stop_on_signals, stream_name};
use super::CliResult;
use super::{Context, UsageError};
use crate::sim::live::mirror::{self, MirrorSpec};
use clap::Args;

#[derive(Debug, Args)]
pub struct DmArgs {
    /// The coefficients' stream, `shm:NAME` (float32, one element per mode, as `cmws
    /// stream` posts them); waited for if not yet there.
    #[arg(long)]
    from: String,
    /// The mirror's command stream, `shm:NAME` (float32, one element per mode; created or
    /// replaced).
    #[arg(long)]
    to: String,
    /// Loop gain: each command adds `gain` times the coefficients measured.
    #[arg(long)]
    gain: f64,
    /// Measurements averaged per update (`[loop] update_frames`); every measurement is
    /// answered with the command standing.
    #[arg(long, default_value_t = 1)]
    every: usize,
    /// Share of the command forgotten at each update (`[loop] leak`), in [0, 1).
    #[arg(long, default_value_t = 0.0)]
    leak: f64,
    /// Stop after this many commands (default: at Ctrl-C).
    #[arg(long)]
    commands: Option<u64>,
    #[command(flatten)]
    realtime: RealTimeArgs,
}

pub fn run(args: DmArgs, _ctx: &Context) -> CliResult {
    let from = stream_name("--from", &args.from)?;
    let to = stream_name("--to", &args.to)?;
    if from == to {
        return Err(UsageError(format!("--from and --to are both shm:{from}")).into());
    }
    if !args.gain.is_finite() || args.gain <= 0.0 || args.gain > 2.0 {
        return Err(UsageError(format!("--gain {}: must be in (0, 2]", args.gain)).into());
    }
    if args.every == 0 {
        return Err(UsageError("--every 0: at least 1 measurement per update".into()).into());
    }
    if !(0.0..1.0).contains(&args.leak) {
        return Err(UsageError(format!("--leak {}: must lie in [0, 1)", args.leak)).into());
    }
    if args.commands == Some(0) {
        return Err(UsageError("--commands 0: at least one command".into()).into());
    }
    if let Some(applied) = args.realtime.apply()? {
        log::info!("real time: {applied}");
    }
    let stop = stop_on_signals()?;
    let spec = MirrorSpec {
        from: &from,
        to: &to,
        gain: args.gain,
        every: args.every,
        leak: args.leak,
        commands: args.commands,
        stop: &stop,
        say: &|notice| eprintln!("{}: {notice}", args.from),
    };
    match mirror::run(&spec)? {
        None => println!("stopped before {} appeared", args.from),
        Some(m) => {
            let rms = m.command.iter().map(|c| c * c).sum::<f64>().sqrt();
            println!(
                "{} commands from {} -> {} at gain {}, {} missed, {} restarts followed; last \
                 command {rms:.4} rad RMS",
                m.commands, args.from, args.to, args.gain, m.missed, m.restarts
            );
        }
    }
    Ok(())
}
