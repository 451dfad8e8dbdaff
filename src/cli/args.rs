//! Argument types shared by several subcommands.

use super::CliResult;

/// `A0:A1:N`.
#[derive(Debug, Clone)]
pub struct Range {
    pub start: f64,
    pub end: f64,
    pub count: usize,
}

impl Range {
    pub fn values(&self) -> Vec<f64> {
        (0..self.count)
            .map(|i| self.start + (self.end - self.start) * i as f64 / (self.count - 1) as f64)
            .collect()
    }
}

/// Parses `A0:A1:N`.
pub fn parse_range(s: &str) -> Result<Range, String> {
    let parts: Vec<&str> = s.split(':').collect();
    let [a, b, n] = parts.as_slice() else {
        return Err(format!("`{s}` is not A0:A1:N"));
    };
    let num = |t: &str| t.trim().parse::<f64>().ok().filter(|v| v.is_finite());
    let (Some(start), Some(end)) = (num(a), num(b)) else {
        return Err(format!("`{s}`: A0 and A1 must be finite numbers"));
    };
    let count = n
        .trim()
        .parse::<usize>()
        .map_err(|_| format!("`{s}`: N must be a whole number"))?;
    if count < 2 || start == end {
        return Err(format!("`{s}`: needs N >= 2 and A0 != A1"));
    }
    Ok(Range { start, end, count })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_parse_and_reject_nonsense() {
        assert_eq!(
            parse_range("-1:1:5").unwrap().values(),
            vec![-1.0, -0.5, 0.0, 0.5, 1.0]
        );
        for bad in ["1:2", "a:1:3", "0:1:1", "0:0:4", "0:1:x", "0:inf:3"] {
            assert!(parse_range(bad).is_err(), "{bad}");
        }
    }
}

/// Per-mode signs (+1/-1) given on the command line.
#[derive(Debug, Clone)]
pub struct Signs(pub Vec<f64>);

/// Parses `--signs` such as `+,-,+,+,-,-` (or `1,-1,...`).
pub fn parse_signs(s: &str) -> Result<Signs, String> {
    s.split(',')
        .map(|t| match t.trim() {
            "+" | "+1" | "1" => Ok(1.0),
            "-" | "-1" => Ok(-1.0),
            other => Err(format!("`{other}` in `{s}` is not + or -")),
        })
        .collect::<Result<Vec<_>, _>>()
        .map(Signs)
}

/// Loads a design and builds its sensor with an APP progress bar.
pub fn build_sensor(path: &std::path::Path, progress: bool) -> CliResult<crate::sensing::Sensor> {
    let design = crate::design::Design::from_file(path)?;
    let total = design.app.as_ref().map_or(0, |a| a.iterations) as u64;
    let pb = super::progress::bar(total, "APP design", progress && total > 0);
    let sensor = crate::sensing::Sensor::build_reporting(&design, &mut |it| {
        pb.set_position(it.iteration as u64 + 1)
    })?;
    pb.finish_and_clear();
    Ok(sensor)
}

/// `--seed S` or `--signs +,-,...`: the per-mode signs of a closed loop's initial aberration.
#[derive(Debug, clap::Args)]
pub struct SignArgs {
    /// Draw the per-mode signs from this seed (default: all positive).
    #[arg(long, conflicts_with = "signs")]
    pub seed: Option<u64>,
    /// Explicit per-mode signs, e.g. `+,-,+,+,-,-`.
    #[arg(long, value_parser = parse_signs, allow_hyphen_values = true)]
    pub signs: Option<Signs>,
}

impl SignArgs {
    /// Signs from `--signs`, else from `--seed`, else all positive; checked against `n` modes.
    pub fn resolve(&self, n: usize) -> Result<Vec<f64>, super::UsageError> {
        match (&self.signs, self.seed) {
            (Some(s), _) if s.0.len() != n => Err(super::UsageError(format!(
                "--signs has {} entries; the design senses {n} modes",
                s.0.len()
            ))),
            (Some(s), _) => Ok(s.0.clone()),
            (None, Some(seed)) => Ok(crate::sim::closed_loop::seeded_signs(n, seed)),
            (None, None) => Ok(vec![1.0; n]),
        }
    }
}
