//! The loop closed on the science frames (`cmws ncpa`), without its I/O: the controller that
//! turns each block of frames' estimates into the mirror's next command at the scenario's
//! gain, leak, update interval and delay ([`Controller`]); what one run of it measured, frame
//! by frame ([`LoopFrame`]); and the statistics of its settled part ([`Settled`],
//! [`improvement`]). `pipeline::science_loop` makes and senses the frames;
//! `products::ncpa` writes what it found.

use super::control::LoopSettings;
use super::observe::Truth;
use crate::optics::metrics::RadialBin;

/// How a run corrects its frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Correction {
    /// The mirror stays flat: the uncorrected dark hole.
    Open,
    /// The sensor's estimates drive the integrator.
    Sensor(LoopSettings),
    /// The true residual in the sensed modes drives it at gain 1 without leak, at the same
    /// cadence and delay: the most any sensor of those modes could give.
    Oracle(LoopSettings),
}

impl Correction {
    /// The run's name (its folder in the product).
    pub fn name(&self) -> &'static str {
        self.kind().name()
    }

    /// Which run it is.
    pub fn kind(&self) -> RunKind {
        match self {
            Self::Open => RunKind::Open,
            Self::Sensor(_) => RunKind::Closed,
            Self::Oracle(_) => RunKind::Oracle,
        }
    }

    /// The settings the integrator runs at (`None`: no updates).
    fn integrator(&self) -> Option<LoopSettings> {
        match *self {
            Self::Open => None,
            Self::Sensor(s) => Some(s),
            Self::Oracle(s) => Some(LoopSettings {
                gain: 1.0,
                leak: 0.0,
                ..s
            }),
        }
    }
}

/// A run of the experiment, as the command line names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RunKind {
    Open,
    Closed,
    Oracle,
}

impl RunKind {
    pub const ALL: [Self; 3] = [Self::Open, Self::Closed, Self::Oracle];

    /// The run's name (its folder in the product).
    pub fn name(self) -> &'static str {
        match self {
            Self::Open => "open",
            Self::Closed => "closed",
            Self::Oracle => "oracle",
        }
    }

    /// The run's correction at the loop's `settings`.
    pub fn correction(self, settings: LoopSettings) -> Correction {
        match self {
            Self::Open => Correction::Open,
            Self::Closed => Correction::Sensor(settings),
            Self::Oracle => Correction::Oracle(settings),
        }
    }
}

impl std::fmt::Display for RunKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The integrator of a run: the command after each update, and the block being gathered.
pub struct Controller {
    settings: Option<LoopSettings>,
    /// `commands[u]`: the mirror's command after `u` updates (rad RMS per sensed mode).
    commands: Vec<Vec<f64>>,
    /// Sum and count of the usable estimates of the block being gathered.
    sum: Vec<f64>,
    used: usize,
    /// Frames recorded so far.
    recorded: usize,
}

impl Controller {
    pub fn new(correction: &Correction, modes: usize) -> Self {
        Self {
            settings: correction.integrator(),
            commands: vec![vec![0.0; modes]],
            sum: vec![0.0; modes],
            used: 0,
            recorded: 0,
        }
    }

    /// Frames before this one have known commands (all of them with no integrator).
    pub fn known_until(&self) -> usize {
        match &self.settings {
            None => usize::MAX,
            Some(s) => self.commands.len() * s.update_frames + s.delay_frames,
        }
    }

    /// The command frame `frame` is made with (below [`Self::known_until`]).
    pub fn command(&self, frame: usize) -> &[f64] {
        let u = self.settings.map_or(0, |s| s.updates_before(frame));
        &self.commands[u]
    }

    /// The newest command (after every update recorded so far).
    pub fn latest(&self) -> &[f64] {
        self.commands.last().expect("the initial command")
    }

    /// Records the next frame's estimate (`None`: flagged, not used); the block's last frame
    /// makes the next command from the mean of its usable estimates (unchanged if none).
    pub fn record(&mut self, estimate: Option<&[f64]>) {
        let Some(s) = self.settings else {
            self.recorded += 1;
            return;
        };
        if let Some(e) = estimate {
            for (a, v) in self.sum.iter_mut().zip(e) {
                *a += v;
            }
            self.used += 1;
        }
        self.recorded += 1;
        if self.recorded % s.update_frames == 0 {
            let last = self.commands.last().expect("the initial command").clone();
            let next = if self.used == 0 {
                last
            } else {
                let n = self.used as f64;
                let mut c: Vec<f64> = last.iter().map(|c| (1.0 - s.leak) * c).collect();
                super::closed_loop::integrate(&mut c, s.gain, self.sum.iter().map(|a| a / n));
                c
            };
            self.commands.push(next);
            self.sum.iter_mut().for_each(|a| *a = 0.0);
            self.used = 0;
        }
    }
}

/// One frame of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopFrame {
    pub time_s: f64,
    /// The mirror's command the frame was made with (rad RMS per sensed mode).
    pub command: Vec<f64>,
    /// The sensor's estimate (rad RMS per sensed mode); `None` where a stage flagged it.
    pub estimate: Option<Vec<f64>>,
    /// Why it was flagged.
    pub flag: Option<String>,
    /// The true residual after the mirror in each sensed mode (rad RMS).
    pub sensed: Vec<f64>,
    /// Its quadrature sum (rad RMS).
    pub sensed_rms: f64,
    /// The true residual outside the sensed modes, tip and tilt included (rad RMS).
    pub outside_rms: f64,
    /// True Strehl without image motion.
    pub strehl: f64,
    /// The `contrast` stage's dark-hole contrast (NaN where flagged).
    pub contrast: f64,
    /// Its contrast in the stage's zone (NaN where flagged or without a zone).
    pub zone_contrast: f64,
    /// The photometry's `(I_k+, I_k-)` per sensed mode (ADU; empty where flagged).
    pub fluxes: Vec<(f64, f64)>,
}

impl LoopFrame {
    /// The frame's record from what made it and what the sensor read.
    pub fn new(
        truth: &Truth,
        command: &[f64],
        estimate: Result<Vec<f64>, String>,
        (contrast, zone_contrast): (f64, f64),
        fluxes: Vec<(f64, f64)>,
    ) -> Self {
        let sensed_rms = truth.sensed.iter().map(|a| a * a).sum::<f64>().sqrt();
        let (estimate, flag) = match estimate {
            Ok(e) => (Some(e), None),
            Err(why) => (None, Some(why)),
        };
        Self {
            time_s: truth.time_s,
            command: command.to_vec(),
            estimate,
            flag,
            sensed: truth.sensed.clone(),
            sensed_rms,
            // the sensed modes are orthonormal on the aperture and piston-free
            outside_rms: (truth.residual_rms.powi(2) - sensed_rms.powi(2))
                .max(0.0)
                .sqrt(),
            strehl: truth.strehl,
            contrast,
            zone_contrast,
            fluxes,
        }
    }
}

/// One run: its frames and the radial contrast of its settled part.
#[derive(Debug, Clone)]
pub struct LoopRun {
    pub correction: Correction,
    pub frames: Vec<LoopFrame>,
    /// Azimuthal mean and 1-sigma over the dark hole's span of the settled frames' mean
    /// normalised image, against separation (lambda0/D).
    pub radial: Vec<RadialBin>,
    pub settled: Settled,
    /// The settled mean of the zone's contrast (none without a zone).
    pub zone: Option<Settled>,
}

/// The experiment: the three runs on one seed and the design's own floors.
pub struct Experiment {
    pub scenario: String,
    pub design: String,
    /// The sensed modes' labels (`4` for Noll 4, ...), in the estimates' order.
    pub modes: Vec<String>,
    pub settings: LoopSettings,
    /// Open, closed, oracle.
    pub runs: Vec<LoopRun>,
    /// The design's noise-free dark hole (`design build`'s curves and means).
    pub floor: crate::sensing::dark_hole::Contrast,
    /// Frames made and sensed per second of wall-clock time, over all runs.
    pub frames_per_s: f64,
    /// The closed run's noise, mode by mode, against the photon-noise prediction.
    pub noise: Vec<ModeNoise>,
    /// The `contrast` stage's zone and the design's noise-free contrast in it, where the
    /// stage has one.
    pub zone: Option<ZoneFloor>,
}

/// A zone of the dark hole and the design's own contrast there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZoneFloor {
    pub centre_lod: [f64; 2],
    pub radius_lod: f64,
    /// The unaberrated, noise-free frame's mean over the zone (of the peak).
    pub floor: f64,
}

impl Experiment {
    /// The run of `name` (`open`, `closed`, `oracle`).
    pub fn run(&self, name: &str) -> Option<&LoopRun> {
        self.runs.iter().find(|r| r.correction.name() == name)
    }

    /// `open / closed` and `open / oracle` settled contrast, each with its error (NaN
    /// without the runs).
    pub fn improvements(&self) -> ((f64, f64), (f64, f64)) {
        self.improvements_of(|r| Some(r.settled))
    }

    /// The same in the zone (NaN without one).
    pub fn zone_improvements(&self) -> ((f64, f64), (f64, f64)) {
        self.improvements_of(|r| r.zone)
    }

    fn improvements_of(
        &self,
        settled: impl Fn(&LoopRun) -> Option<Settled>,
    ) -> ((f64, f64), (f64, f64)) {
        let of = |name: &str| {
            let pair = (
                self.run("open").and_then(&settled),
                self.run(name).and_then(&settled),
            );
            match pair {
                (Some(o), Some(r)) => improvement(&o, &r),
                _ => (f64::NAN, f64::NAN),
            }
        };
        (of("closed"), of("oracle"))
    }

    /// The 2-sigma lower limit of `open / closed` (NaN without the runs).
    pub fn lower_limit(&self) -> f64 {
        match (self.run("open"), self.run("closed")) {
            (Some(o), Some(c)) => improvement_lower_limit(&o.settled, &c.settled),
            _ => f64::NAN,
        }
    }
}

/// The camera as the noise of an aperture's flux needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub gain_e_per_adu: f64,
    pub read_noise_e: f64,
    /// Dark electrons per pixel per frame.
    pub dark_e: f64,
    /// Pixels in one photometric aperture.
    pub aperture_pixels: f64,
}

impl Camera {
    /// The variance (ADU^2) of an aperture's flux of `adu` above the zero level: its
    /// electrons' Poisson noise, and per pixel the read noise, the dark current's Poisson
    /// noise and the 1/12 ADU^2 of rounding to whole ADU.
    pub fn variance(&self, adu: f64) -> f64 {
        let g = self.gain_e_per_adu;
        adu.max(0.0) / g
            + self.aperture_pixels
                * ((self.read_noise_e.powi(2) + self.dark_e) / (g * g) + 1.0 / 12.0)
    }
}

/// The variance of the type-B metric `(I+ - I-) / (I+ + I-)` from its fluxes' variances, to
/// first order: `(2 I- / S^2)^2 var I+ + (2 I+ / S^2)^2 var I-`, `S = I+ + I-`.
pub fn type_b_variance(plus: f64, minus: f64, var_plus: f64, var_minus: f64) -> f64 {
    let s2 = (plus + minus).powi(2);
    (2.0 * minus / s2).powi(2) * var_plus + (2.0 * plus / s2).powi(2) * var_minus
}

/// One sensed mode's noise in a closed run (rad RMS at lambda0).
#[derive(Debug, Clone, PartialEq)]
pub struct ModeNoise {
    pub mode: String,
    /// The estimate's photon, read and dark noise per frame, predicted from the apertures'
    /// mean fluxes through the type-B metric and the reconstructor.
    pub predicted_sigma: f64,
    /// The estimate's scatter about the true residual over the settled frames.
    pub measured_sigma: f64,
    /// The settled residual the prediction gives through the loop ([`loop_noise_gain`]).
    pub predicted_residual: f64,
    /// The true residual's RMS over the settled frames.
    pub measured_residual: f64,
}

/// The RMS residual per unit of white estimate noise per frame of the loop `settings`
/// describes: the integrator, its update interval and delay run on noise alone (a fixed
/// seed, 40,000 frames after 2,000 to settle), as [`Controller`] runs on frames.
pub fn loop_noise_gain(settings: &LoopSettings) -> f64 {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(41);
    let mut ctl = Controller::new(&Correction::Sensor(*settings), 1);
    let (warm, frames) = (2_000, 42_000);
    let mut sum = 0.0;
    for k in 0..frames {
        let residual = -ctl.command(k)[0];
        let n: f64 = StandardNormal.sample(&mut rng);
        ctl.record(Some(&[residual + n]));
        if k >= warm {
            sum += residual * residual;
        }
    }
    (sum / (frames - warm) as f64).sqrt()
}

/// Blocks the settled part is cut into for the error of its mean: the frames' contrast is
/// correlated over the drift and the loop's response, the blocks' means far less.
pub const ERROR_BLOCKS: usize = 10;

/// The mean dark-hole contrast over a run's settled part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settled {
    pub mean: f64,
    /// Standard error of the mean, from [`ERROR_BLOCKS`] consecutive blocks' means.
    pub error: f64,
    /// Unflagged frames averaged.
    pub frames: usize,
    /// The true residual's mean RMS in the sensed modes and outside them (rad).
    pub sensed_rms: f64,
    pub outside_rms: f64,
}

impl Settled {
    /// The dark-hole contrast over the unflagged frames from `after_s` on.
    pub fn of(frames: &[LoopFrame], after_s: f64) -> Self {
        Self::of_measure(frames, after_s, |f| f.contrast)
    }

    /// The contrast `measure` reads from each frame, over the unflagged frames from
    /// `after_s` on where it is finite.
    pub fn of_measure(
        frames: &[LoopFrame],
        after_s: f64,
        measure: impl Fn(&LoopFrame) -> f64,
    ) -> Self {
        let used: Vec<&LoopFrame> = frames
            .iter()
            .filter(|f| f.time_s >= after_s && f.flag.is_none() && measure(f).is_finite())
            .collect();
        let n = used.len();
        let mean_of =
            |f: &dyn Fn(&LoopFrame) -> f64| used.iter().map(|x| f(x)).sum::<f64>() / n as f64;
        let mean = mean_of(&|f| measure(f));
        let blocks = ERROR_BLOCKS.min(n);
        let error = if blocks < 2 {
            f64::NAN
        } else {
            let means: Vec<f64> = (0..blocks)
                .map(|b| {
                    let part = &used[b * n / blocks..(b + 1) * n / blocks];
                    part.iter().map(|f| measure(f)).sum::<f64>() / part.len() as f64
                })
                .collect();
            let m = means.iter().sum::<f64>() / blocks as f64;
            let var = means.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (blocks - 1) as f64;
            (var / blocks as f64).sqrt()
        };
        Self {
            mean,
            error,
            frames: n,
            sensed_rms: mean_of(&|f| f.sensed_rms),
            outside_rms: mean_of(&|f| f.outside_rms),
        }
    }
}

/// The improvement factor `before / after` of two settled means and its error (their
/// relative errors in quadrature).
pub fn improvement(before: &Settled, after: &Settled) -> (f64, f64) {
    let r = before.mean / after.mean;
    let e = r.abs()
        * ((before.error / before.mean).powi(2) + (after.error / after.mean).powi(2)).sqrt();
    (r, e)
}

/// The improvement's 2-sigma lower limit, `before / (after + 2 sigma_after)`: where the
/// corrected contrast is lost in the frames' noise (a faint star), the most the frames can
/// say.
pub fn improvement_lower_limit(before: &Settled, after: &Settled) -> f64 {
    before.mean / (after.mean + 2.0 * after.error)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(gain: f64, update_frames: usize, delay_frames: usize) -> LoopSettings {
        LoopSettings {
            gain,
            leak: 0.0,
            update_frames,
            delay_frames,
            settled_after_s: 0.0,
        }
    }

    /// Runs a controller on a constant aberration `a` the sensor reads perfectly: each
    /// frame's residual is `a - command`. Returns each frame's residual.
    fn residuals(c: Correction, a: f64, frames: usize) -> Vec<f64> {
        let mut ctl = Controller::new(&c, 1);
        (0..frames)
            .map(|k| {
                assert!(
                    k < ctl.known_until(),
                    "frame {k} before its command is known"
                );
                let r = a - ctl.command(k)[0];
                ctl.record(Some(&[r]));
                r
            })
            .collect()
    }

    #[test]
    fn the_integrator_corrects_with_its_sign_gain_and_delay() {
        let (n, d, g) = (4, 2, 0.5);
        let r = residuals(Correction::Sensor(settings(g, n, d)), 0.2, 40);
        // nothing changes before the first block (frames 0-3) has been read and its delay
        // (frames 4-5) passed: the first corrected frame is n + d
        assert!(r[..n + d].iter().all(|&v| v == 0.2), "{r:?}");
        // then the residual falls by the gain: 0.2 (1 - g), and the command holds for a
        // block; a sign error would raise it to 0.3
        assert!((r[n + d] - 0.2 * (1.0 - g)).abs() < 1e-15, "{}", r[n + d]);
        assert!(r[n + d..2 * n + d].iter().all(|&v| v == r[n + d]));
        // the second update measured the block 4-7, of which 4-5 were uncorrected: a delay
        // the integrator sees as a mix of old and new residuals
        let mixed = 0.5 * 0.2 + 0.5 * 0.1;
        assert!((r[2 * n + d] - (r[n + d] - g * mixed)).abs() < 1e-15);
        // and it converges
        assert!(r[39].abs() < 1e-3, "{}", r[39]);
    }

    #[test]
    fn the_oracle_runs_at_gain_one_and_an_open_loop_never_moves() {
        let r = residuals(Correction::Oracle(settings(0.3, 1, 1)), 0.2, 10);
        // frame 0 is read, frame 1 exposed meanwhile, frame 2 corrected in full
        assert_eq!(&r[..2], &[0.2, 0.2]);
        assert!(r[2].abs() < 1e-15, "{r:?}");
        let open = residuals(Correction::Open, 0.2, 10);
        assert!(open.iter().all(|&v| v == 0.2));
    }

    #[test]
    fn a_leak_forgets_and_a_flagged_block_keeps_the_command() {
        let s = LoopSettings {
            leak: 0.1,
            ..settings(1.0, 1, 1)
        };
        let mut ctl = Controller::new(&Correction::Sensor(s), 1);
        ctl.record(Some(&[1.0]));
        assert_eq!(ctl.command(2), &[1.0]);
        ctl.record(None);
        // no usable estimate: the command stands, unleaked
        assert_eq!(ctl.command(3), &[1.0]);
        ctl.record(Some(&[0.0]));
        assert!((ctl.command(4)[0] - 0.9).abs() < 1e-15);
    }

    #[test]
    fn the_loops_noise_gain_is_the_integrators() {
        // one update per frame and one frame of delay: e_k+1 = e_k - g (e_k-1 + n_k-1);
        // for a small gain the residual variance tends to that of the plain integrator,
        // g / (2 - g) per unit noise variance, and the delay raises it
        let s = LoopSettings {
            leak: 0.0,
            ..settings(0.1, 1, 1)
        };
        let f = loop_noise_gain(&s);
        let plain = (0.1f64 / 1.9).sqrt();
        // 40,000 correlated samples (correlation time ~1/g = 10 frames): ~2 % of error
        assert!(f > plain && f < 1.1 * plain, "{f} vs {plain}");
        // averaging 5 frames per update cuts the noise by sqrt(5), as the update sees it
        let slow = loop_noise_gain(&settings(0.1, 5, 1));
        assert!((slow / (plain / 5f64.sqrt()) - 1.0).abs() < 0.15, "{slow}");
    }

    #[test]
    fn a_type_b_metrics_noise_is_its_fluxes_poisson_noise() {
        // equal fluxes of N electrons, Poisson: var m = 2 N / (2 N)^2 = 1 / (2 N)
        let v = type_b_variance(1e4, 1e4, 1e4, 1e4);
        assert!((v * 2e4 - 1.0).abs() < 1e-12, "{v}");
        let cam = Camera {
            gain_e_per_adu: 2.0,
            read_noise_e: 4.0,
            dark_e: 0.0,
            aperture_pixels: 10.0,
        };
        // 100 ADU = 200 e-: 50 ADU^2 of Poisson, 10 x (16 / 4 + 1/12) of the rest
        assert!((cam.variance(100.0) - (50.0 + 10.0 * (4.0 + 1.0 / 12.0))).abs() < 1e-12);
    }

    #[test]
    fn the_settled_mean_and_its_error_come_from_the_frames_after_settling() {
        let frame = |t: f64, c: f64| LoopFrame {
            time_s: t,
            command: vec![],
            estimate: None,
            flag: None,
            sensed: vec![],
            sensed_rms: 0.0,
            outside_rms: 0.0,
            strehl: 1.0,
            contrast: c,
            zone_contrast: f64::NAN,
            fluxes: vec![],
        };
        let mut frames: Vec<LoopFrame> = (0..100).map(|k| frame(k as f64, 1e-3)).collect();
        frames.extend((100..300).map(|k| frame(k as f64, if k % 2 == 0 { 1e-5 } else { 3e-5 })));
        frames[150].flag = Some("flagged".into());
        frames[150].contrast = 1.0;
        let s = Settled::of(&frames, 100.0);
        assert_eq!(s.frames, 199);
        assert!((s.mean / 2e-5 - 1.0).abs() < 0.01, "{}", s.mean);
        // alternating frames: each block of ~20 averages to 2e-5 within 1e-5/20
        assert!(s.error < 1e-6, "{}", s.error);
        let open = Settled::of(&frames[..100], 0.0);
        let (r, _) = improvement(&open, &s);
        assert!((r / 50.0 - 1.0).abs() < 0.01, "{r}");
    }
}
