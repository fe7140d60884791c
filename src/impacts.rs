//! Contact histories and impact statistics: every contact, when it ends, becomes an event
//! (kind, start, duration, approach speed, peak force, dissipated energy), folded into streaming
//! statistics with log-binned histograms, and optionally kept in a full log.

use crate::math::Vec3;

/// Per-contact state carried from step to step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ContactHistory {
    /// Shear spring force on A [N] (zero when not touching), under either
    /// [`crate::config::TangentialSpring`]: the total spring's displacement is
    /// xi = -`shear` * `shear_compliance`, so a state means the same under both.
    pub shear: Vec3,
    /// Whether the two entities touched at the last step.
    pub active: bool,
    /// Milling time of first touch [s].
    pub t_start: f64,
    /// Normal approach speed at first touch [m/s].
    pub approach_speed: f64,
    /// Largest total normal force during the contact [N].
    pub peak_force: f64,
    /// Energy dissipated in the contact so far (viscous normal + shear, friction, rolling) [J].
    pub dissipated: f64,
    /// The compliance 1/k_t [m/N] at which `shear` was stored (the last step's), for laws whose
    /// k_t follows the overlap ([`crate::contact::ShearSpring::CONSTANT`] false); 0 otherwise,
    /// and before the contact's first step.
    pub shear_compliance: f64,
}

/// Kind of contact.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ContactKind {
    /// Two balls.
    BallBall = 0,
    /// A ball and a wall.
    BallWall = 1,
}

/// One finished contact.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImpactEvent {
    /// Kind of contact.
    pub kind: ContactKind,
    /// Milling time of first touch [s].
    pub t_start: f64,
    /// Duration [s].
    pub duration: f64,
    /// Normal approach speed at first touch [m/s].
    pub approach_speed: f64,
    /// Impact energy 0.5 m_c v_n^2 at first touch [J].
    pub impact_energy: f64,
    /// Largest total normal force [N].
    pub peak_force: f64,
    /// Energy dissipated in the contact [J].
    pub dissipated: f64,
}

/// Number of log bins of the histograms, and their range.
pub const HIST_BINS: usize = 60;
/// Lower edge of the impact energy histogram [J]; bins are 10 per decade.
pub const ENERGY_HIST_MIN: f64 = 1e-9;
/// Lower edge of the approach speed histogram [m/s]; bins are 10 per decade.
pub const SPEED_HIST_MIN: f64 = 1e-4;

/// Streaming statistics of one contact kind.
#[derive(Clone, Debug, PartialEq)]
pub struct KindStats {
    /// Finished contacts.
    pub count: u64,
    /// Sum of impact energies [J].
    pub impact_energy_sum: f64,
    /// Sum of dissipated energies [J].
    pub dissipated_sum: f64,
    /// Sum of approach speeds [m/s].
    pub approach_speed_sum: f64,
    /// Sum of durations [s].
    pub duration_sum: f64,
    /// Counts of impact energy in log bins from ENERGY_HIST_MIN, 10 per decade (under/overflow
    /// land in the end bins).
    pub energy_hist: [u64; HIST_BINS],
    /// Counts of approach speed in log bins from SPEED_HIST_MIN, 10 per decade.
    pub speed_hist: [u64; HIST_BINS],
}

impl Default for KindStats {
    fn default() -> Self {
        Self {
            count: 0,
            impact_energy_sum: 0.0,
            dissipated_sum: 0.0,
            approach_speed_sum: 0.0,
            duration_sum: 0.0,
            energy_hist: [0; HIST_BINS],
            speed_hist: [0; HIST_BINS],
        }
    }
}

fn log_bin(value: f64, lowest: f64) -> usize {
    if value <= lowest {
        return 0;
    }
    ((10.0 * (value / lowest).log10()) as usize).min(HIST_BINS - 1)
}

/// Impact statistics of a run, per contact kind.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ImpactStats {
    /// Ball-ball and ball-wall statistics.
    pub kinds: [KindStats; 2],
    /// Full event log (only filled when `keep_log` is set).
    pub log: Vec<ImpactEvent>,
    /// Keep every event, not only the statistics.
    pub keep_log: bool,
}

impl ImpactStats {
    /// Fold a finished contact in.
    pub fn record(&mut self, event: ImpactEvent) {
        let s = &mut self.kinds[event.kind as usize];
        s.count += 1;
        s.impact_energy_sum += event.impact_energy;
        s.dissipated_sum += event.dissipated;
        s.approach_speed_sum += event.approach_speed;
        s.duration_sum += event.duration;
        s.energy_hist[log_bin(event.impact_energy, ENERGY_HIST_MIN)] += 1;
        s.speed_hist[log_bin(event.approach_speed, SPEED_HIST_MIN)] += 1;
        if self.keep_log {
            self.log.push(event);
        }
    }

    /// Forget everything recorded (the start of milling).
    pub fn clear(&mut self) {
        let keep = self.keep_log;
        *self = Self { keep_log: keep, ..Self::default() };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event(kind: ContactKind, impact_energy: f64, approach_speed: f64) -> ImpactEvent {
        ImpactEvent {
            kind,
            t_start: 0.1,
            duration: 2e-5,
            approach_speed,
            impact_energy,
            peak_force: 50.0,
            dissipated: 0.25 * impact_energy,
        }
    }

    #[test]
    fn log_bins_are_ten_per_decade_with_clamped_ends() {
        // 1e-9 J is the lower edge: 1e-8 J is one decade up (bin 10), 3.2e-9 J half a decade (bin 5).
        assert_eq!(log_bin(1e-9, ENERGY_HIST_MIN), 0);
        assert_eq!(log_bin(1.001e-8, ENERGY_HIST_MIN), 10);
        assert_eq!(log_bin(3.2e-9, ENERGY_HIST_MIN), 5);
        // Below the range and far above it land in the end bins.
        assert_eq!(log_bin(1e-15, ENERGY_HIST_MIN), 0);
        assert_eq!(log_bin(0.0, ENERGY_HIST_MIN), 0);
        assert_eq!(log_bin(1e9, ENERGY_HIST_MIN), HIST_BINS - 1);
    }

    #[test]
    fn events_fold_into_their_kind_and_the_log_only_when_kept() {
        let mut stats = ImpactStats::default();
        stats.record(event(ContactKind::BallBall, 1e-6, 0.1));
        stats.record(event(ContactKind::BallWall, 1e-3, 1.0));
        stats.record(event(ContactKind::BallWall, 3e-3, 2.0));
        let (bb, bw) = (&stats.kinds[0], &stats.kinds[1]);
        assert_eq!((bb.count, bw.count), (1, 2));
        assert_eq!(bw.impact_energy_sum, 1e-3 + 3e-3);
        assert_eq!(bw.approach_speed_sum, 3.0);
        assert_eq!(bw.dissipated_sum, 0.25e-3 + 0.75e-3);
        assert_eq!(bw.duration_sum, 4e-5);
        // 1e-6 J is 3 decades above 1e-9 J: bin 30 (or 29 if log10 rounds down); 0.1 m/s is 3
        // decades above 1e-4 m/s likewise.
        assert_eq!(bb.energy_hist.iter().sum::<u64>(), 1);
        assert!(bb.energy_hist[29] + bb.energy_hist[30] == 1);
        assert!(bb.speed_hist[29] + bb.speed_hist[30] == 1);
        assert!(stats.log.is_empty());
        stats.keep_log = true;
        stats.record(event(ContactKind::BallBall, 2e-6, 0.2));
        assert_eq!(stats.log.len(), 1);
        // Clearing (the start of milling) forgets the events but keeps the choice to log.
        stats.clear();
        assert_eq!(stats.kinds[0].count + stats.kinds[1].count, 0);
        assert!(stats.keep_log && stats.log.is_empty());
    }
}
