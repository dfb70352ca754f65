//! Loop timing: compute time per step and the period between step starts,
//! summarised as median / p99 / worst and jitter against the nominal period.
use std::fmt;

/// Timing samples of a control loop, microseconds.
#[derive(Debug, Clone, Default)]
pub struct LoopStats {
    nominal_period_us: f64,
    compute_us: Vec<f32>,
    period_us: Vec<f32>,
}

/// Order statistics of one series, microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Quantiles {
    pub median: f64,
    pub p99: f64,
    pub worst: f64,
}

impl Quantiles {
    /// Nearest-rank quantiles of `values` (zeros when empty).
    pub fn of(values: &[f32]) -> Self {
        if values.is_empty() {
            return Self::default();
        }
        let mut v: Vec<f32> = values.iter().copied().filter(|x| x.is_finite()).collect();
        v.sort_by(f32::total_cmp);
        let at = |q: f64| {
            let i = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
            v[i] as f64
        };
        Self { median: at(0.5), p99: at(0.99), worst: v.last().copied().unwrap_or(0.0) as f64 }
    }
}

/// A summary of a run's loop timing.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TimingSummary {
    pub steps: usize,
    pub nominal_period_us: f64,
    pub compute: Quantiles,
    pub period: Quantiles,
    /// |period - nominal|.
    pub jitter: Quantiles,
    /// Steps whose compute took longer than the period (overruns).
    pub overruns: usize,
}

impl LoopStats {
    pub fn new(nominal_period_s: f64) -> Self {
        Self { nominal_period_us: nominal_period_s * 1e6, ..Default::default() }
    }
    pub fn record(&mut self, compute_us: f32, period_us: Option<f32>) {
        self.compute_us.push(compute_us);
        if let Some(p) = period_us {
            self.period_us.push(p);
        }
    }
    pub fn summary(&self) -> TimingSummary {
        let jitter: Vec<f32> = self.period_us.iter().map(|p| (*p as f64 - self.nominal_period_us).abs() as f32).collect();
        TimingSummary {
            steps: self.compute_us.len(),
            nominal_period_us: self.nominal_period_us,
            compute: Quantiles::of(&self.compute_us),
            period: Quantiles::of(&self.period_us),
            jitter: Quantiles::of(&jitter),
            overruns: self.compute_us.iter().filter(|&&c| c as f64 > self.nominal_period_us).count(),
        }
    }
}

impl fmt::Display for TimingSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{} steps at a nominal {:.0} us period", self.steps, self.nominal_period_us)?;
        writeln!(f, "  {:<18} {:>10} {:>10} {:>10}", "us", "median", "p99", "worst")?;
        for (name, q) in [("step compute", self.compute), ("period", self.period), ("jitter |dT|", self.jitter)] {
            writeln!(f, "  {:<18} {:>10.1} {:>10.1} {:>10.1}", name, q.median, q.p99, q.worst)?;
        }
        write!(f, "  overruns (compute > period): {}", self.overruns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_and_jitter_of_a_known_series() {
        let mut s = LoopStats::new(0.02);
        for i in 1..=100 {
            s.record(i as f32, Some(20_000.0 + if i == 100 { 5_000.0 } else { 10.0 }));
        }
        let t = s.summary();
        assert_eq!(t.steps, 100);
        assert_eq!(t.compute.median, 50.0);
        assert_eq!(t.compute.p99, 99.0);
        assert_eq!(t.compute.worst, 100.0);
        assert_eq!(t.jitter.median, 10.0);
        assert_eq!(t.jitter.worst, 5_000.0);
        assert_eq!(t.overruns, 0);
        assert!(t.to_string().contains("step compute"));
    }
}
