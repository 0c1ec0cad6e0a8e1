//! A rate loop on absolute deadlines: tick k is due at start + k·period, so a slow tick delays
//! the next one but never shifts the schedule. Late ticks and overruns are counted.

use std::collections::VecDeque;
use std::time::Duration;

use crate::time::{monotonic_ns, Clock, Nanos};

/// What happened at one wake-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// Index of the deadline this tick serves.
    pub index: u64,
    /// When the tick was due.
    pub deadline: Nanos,
    /// How late the wake-up was (>= 0).
    pub lateness: Nanos,
    /// Deadlines skipped because the loop fell more than a period behind.
    pub skipped: u64,
}

/// The pure schedule, separate from sleeping so it can be tested with made-up times.
#[derive(Debug, Clone)]
pub struct DeadlineSchedule {
    start: Nanos,
    period: Nanos,
    next_index: u64,
    overruns: u64,
    skipped: u64,
}

impl DeadlineSchedule {
    pub fn new(start: Nanos, period: Nanos) -> Self {
        assert!(period > 0, "a rate loop needs a positive period");
        DeadlineSchedule { start, period, next_index: 0, overruns: 0, skipped: 0 }
    }

    pub fn next_deadline(&self) -> Nanos {
        self.start + self.next_index as Nanos * self.period
    }

    /// Records a wake-up at `now` for the next deadline. A wake-up a full period or more late is
    /// an overrun: the deadlines already past are skipped, keeping the phase.
    pub fn wake(&mut self, now: Nanos) -> Tick {
        let deadline = self.next_deadline();
        let lateness = (now - deadline).max(0);
        let behind = (lateness / self.period) as u64;
        if behind > 0 {
            self.overruns += 1;
            self.skipped += behind;
        }
        let index = self.next_index + behind;
        self.next_index = index + 1;
        let served = self.start + index as Nanos * self.period;
        Tick { index, deadline: served, lateness: now - served, skipped: behind }
    }

    pub fn period(&self) -> Nanos {
        self.period
    }

    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    pub fn skipped(&self) -> u64 {
        self.skipped
    }
}

/// Rolling statistics of wake-up lateness and of the period between ticks.
#[derive(Debug, Clone)]
pub struct LoopStats {
    window: usize,
    lateness: VecDeque<Nanos>,
    periods: VecDeque<Nanos>,
    last_wake: Option<Nanos>,
}

/// Percentile summary of a window.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Summary {
    pub count: usize,
    pub mean: f64,
    pub p50: Nanos,
    pub p99: Nanos,
    pub max: Nanos,
}

impl LoopStats {
    pub fn new(window: usize) -> Self {
        LoopStats { window: window.max(1), lateness: VecDeque::new(), periods: VecDeque::new(), last_wake: None }
    }

    pub fn record(&mut self, wake: Nanos, lateness: Nanos) {
        push_bounded(&mut self.lateness, lateness, self.window);
        if let Some(last) = self.last_wake {
            push_bounded(&mut self.periods, wake - last, self.window);
        }
        self.last_wake = Some(wake);
    }

    pub fn lateness(&self) -> Summary {
        summarize(self.lateness.iter().copied())
    }

    pub fn periods(&self) -> Summary {
        summarize(self.periods.iter().copied())
    }

    /// |period − nominal|: the jitter of the tick spacing.
    pub fn jitter(&self, nominal: Nanos) -> Summary {
        summarize(self.periods.iter().map(|p| (p - nominal).abs()))
    }
}

fn push_bounded(queue: &mut VecDeque<Nanos>, value: Nanos, window: usize) {
    if queue.len() == window {
        queue.pop_front();
    }
    queue.push_back(value);
}

/// Median, p99 and max of a set of samples (nearest-rank percentiles).
pub fn summarize(samples: impl Iterator<Item = Nanos>) -> Summary {
    let mut sorted: Vec<Nanos> = samples.collect();
    if sorted.is_empty() {
        return Summary::default();
    }
    sorted.sort_unstable();
    let rank = |p: f64| sorted[(((sorted.len() as f64) * p).ceil() as usize).clamp(1, sorted.len()) - 1];
    Summary {
        count: sorted.len(),
        mean: sorted.iter().map(|&v| v as f64).sum::<f64>() / sorted.len() as f64,
        p50: rank(0.50),
        p99: rank(0.99),
        max: *sorted.last().unwrap(),
    }
}

/// The loop itself: sleeps until each deadline on the monotonic clock (wall) or until sim time
/// reaches it (sim), then reports the tick.
pub struct RateLoop {
    clock: Clock,
    schedule: Option<DeadlineSchedule>,
    period: Nanos,
    stall_timeout: Duration,
    /// Wall clock: sleep until this long before each deadline, then spin to it.
    spin: Nanos,
    pub stats: LoopStats,
}

impl RateLoop {
    pub fn new(clock: Clock, rate_hz: f64) -> Self {
        let period = (1e9 / rate_hz).round() as Nanos;
        RateLoop {
            clock,
            schedule: None,
            period,
            stall_timeout: Duration::from_millis(100),
            spin: 0,
            stats: LoopStats::new(2000),
        }
    }

    /// On the wall clock, wake `spin` before each deadline and spin to it: the wake-up latency of
    /// the sleep is spent before the deadline instead of after it.
    pub fn with_spin(mut self, spin: Duration) -> Self {
        self.spin = spin.as_nanos() as Nanos;
        self
    }

    /// How long a sim-time wait may last before [`RateLoop::wait`] returns `None` (sim stalled).
    pub fn with_stall_timeout(mut self, timeout: Duration) -> Self {
        self.stall_timeout = timeout;
        self
    }

    pub fn period(&self) -> Nanos {
        self.period
    }

    fn now(&self) -> Option<Nanos> {
        if self.clock.is_sim() {
            self.clock.now()
        } else {
            Some(monotonic_ns())
        }
    }

    /// Waits for the next deadline. `None` when sim time has not started or stalled for longer
    /// than the stall timeout (the caller decides what a stall means, e.g. the sim has gone).
    pub fn wait(&mut self) -> Option<Tick> {
        if self.schedule.is_none() {
            let start = match self.now() {
                Some(t) => t,
                None => self.clock.wait_until(0, self.stall_timeout)?,
            };
            // Align to a multiple of the period so nodes on the same clock tick together.
            let aligned = (start + self.period - 1).div_euclid(self.period) * self.period;
            self.schedule = Some(DeadlineSchedule::new(aligned, self.period));
        }
        let deadline = self.schedule.as_ref().unwrap().next_deadline();
        let now = if self.clock.is_sim() {
            let t = self.clock.wait_until(deadline, self.stall_timeout)?;
            if t < deadline {
                return None;
            }
            t
        } else {
            crate::time::sleep_until_monotonic(deadline - self.spin);
            let mut now = monotonic_ns();
            while now < deadline {
                std::hint::spin_loop();
                now = monotonic_ns();
            }
            now
        };
        let tick = self.schedule.as_mut().unwrap().wake(now);
        self.stats.record(now, tick.lateness);
        Some(tick)
    }

    pub fn overruns(&self) -> u64 {
        self.schedule.as_ref().map_or(0, |s| s.overruns())
    }

    pub fn skipped(&self) -> u64 {
        self.schedule.as_ref().map_or(0, |s| s.skipped())
    }

    /// On the wall clock, how long until [`RateLoop::wait`] would wake for the next deadline (its
    /// spin included); `None` on sim time or before the first tick.
    pub fn until_wake(&self) -> Option<Duration> {
        if self.clock.is_sim() {
            return None;
        }
        let wake = self.schedule.as_ref()?.next_deadline() - self.spin;
        Some(Duration::from_nanos((wake - monotonic_ns()).max(0) as u64))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_time_ticks_follow_the_absolute_schedule() {
        let mut s = DeadlineSchedule::new(1000, 5);
        for k in 0..100 {
            let due = s.next_deadline();
            assert_eq!(due, 1000 + 5 * k);
            let tick = s.wake(due + 1);
            assert_eq!((tick.index, tick.lateness, tick.skipped), (k as u64, 1, 0));
        }
        assert_eq!(s.overruns(), 0);
    }

    #[test]
    fn a_late_tick_delays_but_does_not_shift_the_schedule() {
        let mut s = DeadlineSchedule::new(0, 10);
        s.wake(0);
        // 4 ns late: still tick 1, the next one stays due at 20.
        assert_eq!(s.wake(14).lateness, 4);
        assert_eq!(s.next_deadline(), 20);
    }

    #[test]
    fn overruns_skip_missed_deadlines_and_are_counted() {
        let mut s = DeadlineSchedule::new(0, 10);
        s.wake(0);
        let tick = s.wake(35); // due at 10; 20 and 30 also passed
        assert_eq!((tick.index, tick.deadline, tick.lateness, tick.skipped), (3, 30, 5, 2));
        assert_eq!((s.overruns(), s.skipped(), s.next_deadline()), (1, 2, 40));
    }

    #[test]
    fn summaries_use_nearest_rank() {
        let s = summarize((1..=100).map(|v| v as Nanos));
        assert_eq!((s.p50, s.p99, s.max, s.count), (50, 99, 100, 100));
        assert_eq!(summarize(std::iter::empty()).count, 0);
    }

    #[test]
    fn jitter_is_distance_from_the_nominal_period() {
        let mut stats = LoopStats::new(10);
        for (wake, late) in [(0, 0), (10, 0), (21, 1), (29, 0)] {
            stats.record(wake, late);
        }
        let j = stats.jitter(10);
        assert_eq!((j.max, j.count, j.p50), (2, 3, 1));
    }

    #[test]
    fn the_time_until_the_next_wake_is_known_on_the_wall_clock_only() {
        let mut wall = RateLoop::new(Clock::wall(), 200.0).with_spin(Duration::from_micros(200));
        assert_eq!(wall.until_wake(), None, "before the first tick");
        wall.wait().unwrap();
        let left = wall.until_wake().unwrap();
        // The next deadline is one 5 ms period after the one just taken, the wake 200 µs before it.
        assert!(left <= Duration::from_micros(4800), "{left:?}");
        let sim = RateLoop::new(Clock::sim(), 200.0);
        assert_eq!(sim.until_wake(), None);
    }

    #[test]
    fn sim_loop_ticks_on_sim_time_and_reports_a_stall() {
        let clock = Clock::sim();
        let mut rate = RateLoop::new(clock.clone(), 50.0).with_stall_timeout(Duration::from_millis(50));
        let feeder = clock.clone();
        // The newest deadline this thread has taken. The feeder does not step past a 20 ms
        // deadline before it has been taken: the loop skips a deadline that sim time has already
        // passed when it wakes (by design), and a loaded CI host once kept this thread off the
        // CPU long enough to skip 100 ms.
        let taken = std::sync::Arc::new(std::sync::atomic::AtomicI64::new(0));
        let seen = taken.clone();
        let handle = std::thread::spawn(move || {
            for k in 1..=40 {
                let previous: Nanos = (k - 1) * 5_000_000;
                if previous > 0 && previous % 20_000_000 == 0 {
                    let patience = std::time::Instant::now() + Duration::from_secs(2);
                    while seen.load(std::sync::atomic::Ordering::Acquire) < previous
                        && std::time::Instant::now() < patience
                    {
                        std::thread::sleep(Duration::from_micros(50));
                    }
                }
                feeder.set_sim_time(k * 5_000_000);
                std::thread::sleep(Duration::from_micros(300));
            }
        });
        let mut ticks = Vec::new();
        while let Some(tick) = rate.wait() {
            ticks.push(tick.deadline);
            taken.store(tick.deadline, std::sync::atomic::Ordering::Release);
        }
        handle.join().unwrap();
        // 5 ms sim steps up to 200 ms; 50 Hz deadlines every 20 ms from the first aligned one.
        assert!(ticks.len() >= 9, "{ticks:?}");
        assert!(ticks.windows(2).all(|w| w[1] - w[0] == 20_000_000), "{ticks:?}");
    }
}
