//! Real-time settings for a node's tick thread (a launch config node's `realtime:`): SCHED_FIFO at
//! a priority, memory locked, pinned to a core, minimal timer slack, and a short spin before each
//! deadline. Each is applied where the system allows it; where it does not, the node logs why and
//! runs on (a robot without the rights still walks, with the jitter `abot bench bridge` shows).

use serde::{Deserialize, Serialize};

/// What a node asks for. All optional: an empty one changes nothing.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealtimeConfig {
    /// SCHED_FIFO priority of the tick thread, 1–99 (DDS's own threads stay SCHED_OTHER).
    #[serde(default)]
    pub priority: Option<i32>,
    /// mlockall(MCL_CURRENT | MCL_FUTURE): no page fault in the loop.
    #[serde(default)]
    pub lock_memory: bool,
    /// The CPU the tick thread runs on.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// The thread's timer slack, ns (Linux's default is 50 µs; 1 is the least).
    #[serde(default)]
    pub timer_slack_ns: Option<u64>,
    /// Sleep until this long before each deadline, then spin to it, µs (0: sleep to it).
    #[serde(default)]
    pub spin_us: f64,
}

/// One setting's outcome, for the log and `abot bench bridge`.
#[derive(Debug, Clone, PartialEq)]
pub struct Applied {
    pub what: String,
    pub result: Result<(), String>,
}

impl RealtimeConfig {
    pub fn validate(&self) -> Result<(), String> {
        if let Some(p) = self.priority {
            if !(1..=99).contains(&p) {
                return Err(format!("realtime.priority must be in 1..=99 (SCHED_FIFO), got {p}"));
            }
        }
        if let Some(cpu) = self.cpu {
            if cpu >= libc::CPU_SETSIZE as usize {
                return Err(format!("realtime.cpu {cpu} is beyond the CPU set"));
            }
        }
        if !(self.spin_us.is_finite() && (0.0..=2000.0).contains(&self.spin_us)) {
            return Err(format!("realtime.spin_us must be in [0, 2000], got {}", self.spin_us));
        }
        Ok(())
    }

    /// The spin before each deadline.
    pub fn spin(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.spin_us / 1e6)
    }

    /// Applies every setting to the calling thread (memory locking: to the process), each on its
    /// own: one refused does not stop the others.
    pub fn apply(&self) -> Vec<Applied> {
        let mut out = Vec::new();
        if self.lock_memory {
            // SAFETY: mlockall takes flags only.
            let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
            out.push(Applied {
                what: "memory locked (mlockall)".into(),
                result: os_result(rc, "CAP_IPC_LOCK or a memlock limit"),
            });
        }
        if let Some(cpu) = self.cpu {
            // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET writes inside it (cpu < CPU_SETSIZE).
            let rc = unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
            };
            out.push(Applied {
                what: format!("pinned to CPU {cpu}"),
                result: os_result(rc, "the CPU must be online and allowed"),
            });
        }
        if let Some(slack) = self.timer_slack_ns {
            // SAFETY: PR_SET_TIMERSLACK takes one integer argument.
            let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, slack.max(1) as libc::c_ulong, 0, 0, 0) };
            out.push(Applied { what: format!("timer slack {} ns", slack.max(1)), result: os_result(rc, "") });
        }
        if let Some(priority) = self.priority {
            let param = libc::sched_param { sched_priority: priority };
            // SAFETY: the calling thread's own handle and a valid sched_param.
            let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
            let result = if rc == 0 {
                Ok(())
            } else {
                Err(format!("{} (needs CAP_SYS_NICE or an rtprio limit)", std::io::Error::from_raw_os_error(rc)))
            };
            out.push(Applied { what: format!("SCHED_FIFO priority {priority}"), result });
        }
        if self.spin_us > 0.0 {
            out.push(Applied { what: format!("spin {} us before each deadline", self.spin_us), result: Ok(()) });
        }
        out
    }

    /// [`Self::apply`], each outcome logged; a refusal is a warning naming the fallback.
    pub fn apply_logged(&self) -> Vec<Applied> {
        let applied = self.apply();
        for a in &applied {
            match &a.result {
                Ok(()) => log::info!("real-time: {}", a.what),
                Err(why) => log::warn!("real-time: {} refused: {why}; running without it", a.what),
            }
        }
        applied
    }
}

fn os_result(rc: i32, hint: &str) -> Result<(), String> {
    if rc == 0 {
        return Ok(());
    }
    let error = std::io::Error::last_os_error();
    Err(if hint.is_empty() { error.to_string() } else { format!("{error} ({hint})") })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_settings_are_refused_and_an_empty_one_does_nothing() {
        for (yaml, why) in [
            ("priority: 0", "1..=99"),
            ("priority: 120", "1..=99"),
            ("spin_us: -1", "spin_us"),
            ("cpu: 100000", "beyond"),
        ] {
            let config: RealtimeConfig = serde_yaml::from_str(yaml).unwrap();
            assert!(config.validate().unwrap_err().contains(why), "{yaml}");
        }
        assert!(serde_yaml::from_str::<RealtimeConfig>("prio: 80").is_err(), "unknown key");
        assert!(RealtimeConfig::default().apply().is_empty());
    }

    #[test]
    fn each_setting_is_applied_or_refused_with_a_reason_on_its_own_thread() {
        let config = RealtimeConfig { priority: Some(10), timer_slack_ns: Some(1), cpu: Some(0), ..Default::default() };
        // On a thread of its own, so the test runner's threads keep their scheduling.
        let applied = std::thread::spawn(move || config.apply()).join().unwrap();
        assert_eq!(applied.len(), 3);
        for a in &applied {
            if let Err(why) = &a.result {
                assert!(!why.is_empty(), "{}: a refusal says why", a.what);
            }
        }
        let slack = applied.iter().find(|a| a.what.starts_with("timer slack")).unwrap();
        assert_eq!(slack.result, Ok(()), "prctl(PR_SET_TIMERSLACK) needs no rights");
    }
}
