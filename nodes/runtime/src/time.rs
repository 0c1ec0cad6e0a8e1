//! Time: ROS stamps, the wall or simulated clock, and the monotonic clock the rate loop sleeps on.

use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

pub use abot_msgs::time::{from_ros_time, to_ros_time, Nanos};

/// CLOCK_MONOTONIC in nanoseconds.
pub fn monotonic_ns() -> Nanos {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec * 1_000_000_000 + ts.tv_nsec
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline` (absolute, so sleeps do not accumulate drift).
pub fn sleep_until_monotonic(deadline: Nanos) {
    let ts = libc::timespec { tv_sec: deadline.div_euclid(1_000_000_000), tv_nsec: deadline.rem_euclid(1_000_000_000) };
    // SAFETY: clock_nanosleep reads the timespec; EINTR just retries.
    while unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) }
        == libc::EINTR
    {}
}

fn wall_ns() -> Nanos {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as Nanos).unwrap_or(0)
}

/// Simulated time, advanced by `/clock` messages, with waiting.
#[derive(Default)]
struct SimTime {
    now: Mutex<Option<Nanos>>,
    advanced: Condvar,
}

/// The node's clock: wall time, or sim time from `/clock` when `use_sim_time` is set.
#[derive(Clone)]
pub struct Clock {
    sim: Option<Arc<SimTime>>,
}

impl Clock {
    pub fn wall() -> Clock {
        Clock { sim: None }
    }

    /// A sim clock that starts unset; feed it with [`Clock::set_sim_time`].
    pub fn sim() -> Clock {
        Clock { sim: Some(Arc::default()) }
    }

    pub fn is_sim(&self) -> bool {
        self.sim.is_some()
    }

    /// Current ROS time; `None` for a sim clock that has not received `/clock` yet.
    pub fn now(&self) -> Option<Nanos> {
        match &self.sim {
            None => Some(wall_ns()),
            Some(sim) => *sim.now.lock().unwrap(),
        }
    }

    /// Sim time moves forward only: an older `/clock` (a replay restarting) is ignored unless
    /// `allow_reset`.
    pub fn set_sim_time(&self, ns: Nanos) {
        if let Some(sim) = &self.sim {
            let mut now = sim.now.lock().unwrap();
            if now.is_none_or(|t| ns >= t) {
                *now = Some(ns);
                sim.advanced.notify_all();
            }
        }
    }

    /// Waits until sim time reaches `t` or `timeout` of wall time passes; returns the sim time
    /// then. For a wall clock it sleeps until `t` and returns it.
    pub fn wait_until(&self, t: Nanos, timeout: Duration) -> Option<Nanos> {
        match &self.sim {
            None => {
                let delta = t - wall_ns();
                if delta > 0 {
                    sleep_until_monotonic(monotonic_ns() + delta);
                }
                Some(wall_ns())
            }
            Some(sim) => {
                let guard = sim.now.lock().unwrap();
                let (guard, _) =
                    sim.advanced.wait_timeout_while(guard, timeout, |now| now.is_none_or(|n| n < t)).unwrap();
                *guard
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_clock_waits_for_clock_messages_and_never_goes_back() {
        let clock = Clock::sim();
        assert_eq!(clock.now(), None);
        let feeder = clock.clone();
        let handle = std::thread::spawn(move || {
            for k in 1..=10 {
                std::thread::sleep(Duration::from_millis(2));
                feeder.set_sim_time(k * 5_000_000);
            }
        });
        assert_eq!(clock.wait_until(20_000_000, Duration::from_secs(5)).map(|t| t >= 20_000_000), Some(true));
        handle.join().unwrap();
        clock.set_sim_time(1);
        assert_eq!(clock.now(), Some(50_000_000));
        // Stalled sim: the wait gives up after the timeout and reports where time stands.
        assert_eq!(clock.wait_until(1_000_000_000, Duration::from_millis(20)), Some(50_000_000));
    }
}
