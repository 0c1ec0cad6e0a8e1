//! glibc malloc settings for nodes that run for hours.
//!
//! With its defaults, glibc malloc gives each thread that allocates an arena of its own (up to
//! eight per core) and raises its mmap and trim thresholds after large frees, so memory freed
//! after a burst stays with the process. DDS has such bursts: when a peer dies or stops, a
//! reliable writer keeps every sample that peer has not acknowledged, and a peer that joins is
//! handed the whole history to repair. Under heaptrack, in 12 minutes of `abot soak`, the motor
//! bridge's live heap peaked at 14.7 MB in those bursts and ended at 8.6 MB, while its RSS kept
//! what the peaks had touched, arena by arena: +36 MB in the 60-minute soak, in steps at other
//! nodes' faults. Two arenas and fixed 128 KiB thresholds bound what malloc keeps beyond the live
//! heap: large buffers go back to the kernel when freed, and freed memory at an arena's top is
//! returned past 128 KiB.
//!
//! Set before the node starts its threads (an arena is chosen per thread at its first
//! allocation). The environment wins: `MALLOC_ARENA_MAX`, `MALLOC_MMAP_THRESHOLD_` or
//! `MALLOC_TRIM_THRESHOLD_` set there are left as they are, so is everything where
//! `GLIBC_TUNABLES` names `glibc.malloc`, and `ABOT_MALLOC_DEFAULTS=1` keeps glibc's defaults
//! altogether (to compare). A node whose tick thread runs at real-time priority keeps an arena per
//! thread: sharing one with DDS's ordinary threads would make its ticks wait on their locks.

/// Arenas shared by all of a node's threads.
pub const ARENA_MAX: i32 = 2;
/// Allocations from this size up are mapped on their own and unmapped when freed; free memory at
/// an arena's top beyond this is given back. Fixed (glibc raises the default, 128 KiB, after
/// large frees, so that later ones stay in the heap).
pub const THRESHOLD_BYTES: i32 = 128 * 1024;

/// Whether the environment leaves malloc's settings to us.
fn ours() -> bool {
    std::env::var_os("ABOT_MALLOC_DEFAULTS").is_none()
        && !std::env::var("GLIBC_TUNABLES").is_ok_and(|t| t.contains("glibc.malloc"))
}

/// Applies the settings (the arena limit only if `share_arenas`), each unless the environment
/// sets it; returns the ones applied.
pub fn bound_retained_memory(share_arenas: bool) -> Vec<&'static str> {
    let mut applied = Vec::new();
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    if ours() {
        let settings = [
            ("MALLOC_ARENA_MAX", libc::M_ARENA_MAX, ARENA_MAX),
            ("MALLOC_MMAP_THRESHOLD_", libc::M_MMAP_THRESHOLD, THRESHOLD_BYTES),
            ("MALLOC_TRIM_THRESHOLD_", libc::M_TRIM_THRESHOLD, THRESHOLD_BYTES),
        ];
        for (env, param, value) in settings.into_iter().filter(|s| share_arenas || s.1 != libc::M_ARENA_MAX) {
            // SAFETY: mallopt only sets a malloc parameter; it returns 0 on a refused value.
            if std::env::var_os(env).is_none() && unsafe { libc::mallopt(param, value) } == 1 {
                applied.push(env);
            }
        }
    }
    applied
}

/// Gives free memory inside the arenas back to the kernel now and then (`malloc_trim`): what the
/// thresholds cannot return, the small chunks of a burst scattered through an arena, once they
/// are free. Called from a node's loop between ticks; it reports how long a trim took.
#[derive(Debug)]
pub struct Trimmer {
    period: std::time::Duration,
    next: std::time::Instant,
    on: bool,
    longest: std::time::Duration,
}

/// One trim: how long it took, and whether no trim before took as long.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trim {
    pub took: std::time::Duration,
    pub longest: bool,
}

/// How often a node's loop trims.
pub const TRIM_PERIOD: std::time::Duration = std::time::Duration::from_secs(5);

impl Trimmer {
    /// Off where the environment sets malloc's defaults, off glibc, and where the process's
    /// memory is locked (`mlockall`: the kernel keeps locked pages whatever malloc gives back).
    pub fn new(period: std::time::Duration, memory_locked: bool) -> Self {
        let on = cfg!(all(target_os = "linux", target_env = "gnu")) && ours() && !memory_locked;
        Trimmer { period, next: std::time::Instant::now() + period, on, longest: std::time::Duration::ZERO }
    }

    /// Trims if a period has passed since the last trim.
    pub fn maybe_trim(&mut self) -> Option<Trim> {
        let now = std::time::Instant::now();
        if !self.on || now < self.next {
            return None;
        }
        self.next = now + self.period;
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        // SAFETY: malloc_trim only returns free memory to the kernel.
        unsafe {
            libc::malloc_trim(0);
        }
        let took = now.elapsed();
        let longest = took > self.longest;
        self.longest = self.longest.max(took);
        Some(Trim { took, longest })
    }
}

#[cfg(test)]
mod tests {
    #[test]
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fn the_settings_are_accepted_unless_the_environment_has_them() {
        for share_arenas in [false, true] {
            let applied = super::bound_retained_memory(share_arenas);
            for env in ["MALLOC_ARENA_MAX", "MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_"] {
                let wanted = share_arenas || env != "MALLOC_ARENA_MAX";
                let expected = wanted && std::env::var_os(env).is_none() && super::ours();
                assert_eq!(applied.contains(&env), expected, "{env}: {applied:?}");
            }
        }
    }

    #[test]
    fn a_node_with_locked_memory_does_not_trim() {
        let mut locked = super::Trimmer::new(std::time::Duration::ZERO, true);
        assert_eq!(locked.maybe_trim(), None);
        let mut free = super::Trimmer::new(std::time::Duration::ZERO, false);
        assert_eq!(free.maybe_trim().is_some(), cfg!(target_env = "gnu") && super::ours());
    }
}
