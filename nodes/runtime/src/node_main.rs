//! One loop for every node: a node declares its parameters and topics and what one tick does
//! ([`NodeMain`]); [`run_node`] is its whole `main` — arguments and params file, DDS shell, wall or
//! sim clock, lockstep waits, rate statistics, clean shutdown on SIGINT/SIGTERM, and the exit code.

use std::process::ExitCode;
use std::time::Duration;

use ros2_client::Node;

use crate::rate::RateLoop;
use crate::time::Nanos;
use crate::{NodeSetup, Parameters, Shell};

/// How a node's ticks are driven.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Schedule {
    /// At this rate on the node's clock (wall, or sim time in lockstep).
    Rate(f64),
    /// One tick per event of [`NodeMain::next_event`] (the bridge in lockstep: one per robot state).
    Events,
}

/// What one tick gets from the loop.
pub struct Tick<'a> {
    /// The node's time for this tick: the deadline on sim time (exact, so lockstep runs repeat),
    /// the clock's reading on wall time.
    pub now: Nanos,
    /// Ticks run before this one.
    pub index: u64,
    /// On sim time, how long a tick may wait for the inputs of its instant (`sync_timeout_ms`);
    /// zero on wall time, where a tick takes what has arrived.
    pub sync_wait: Duration,
    /// The rate loop, for status reports of period and jitter (`Schedule::Rate` only).
    pub rate: Option<&'a RateLoop>,
}

impl Tick<'_> {
    /// True every `n`-th tick (status messages at a fraction of the tick rate).
    pub fn every(&self, n: u64) -> bool {
        self.index.is_multiple_of(n)
    }
}

/// Every how many ticks of a `loop_hz` loop a topic declared at a lower rate is published (its
/// `rate_hz` in `msgs/topics.yaml`; every tick for one on demand or faster).
pub fn every_nth(loop_hz: f64, topic: &abot_msgs::topic::TopicDecl) -> u64 {
    topic.rate_hz.map_or(1, |hz| (loop_hz / hz).round().max(1.0) as u64)
}

/// A node: its declarations and its tick. The logic stays in the node's pure core; this is the
/// wiring around it.
pub trait NodeMain: Sized {
    /// The node's name when run without a params file.
    const NAME: &'static str;
    /// What `configure` hands to `connect`: the checked parameters, the loaded files, the core.
    type Config;

    /// Declares and checks the parameters and builds the core (no DDS yet: a bad parameter stops
    /// the node before it joins the graph).
    fn configure(params: &mut Parameters) -> anyhow::Result<Self::Config>;

    /// Declares the topics on the started DDS node.
    fn connect(config: Self::Config, node: &mut Node) -> anyhow::Result<Self>;

    /// How ticks are driven; `sim_clock` when the node runs on sim time (lockstep).
    fn schedule(&self, sim_clock: bool) -> Schedule;

    /// With `Schedule::Events`: waits up to `timeout` for the next event, and gives its time.
    fn next_event(&mut self, _timeout: Duration) -> Option<Nanos> {
        None
    }

    /// One tick: take the inputs, step the core, publish.
    fn tick(&mut self, tick: &Tick);

    /// With `Schedule::Rate` on the wall clock, between ticks: waits for the inputs that must not
    /// wait for the next tick and handles them (the bridge relays each robot state as it
    /// arrives), returning within `budget`. Nothing by default.
    fn between_ticks(&mut self, _budget: Duration) {}

    /// True when the node has done its job and should stop (as if asked to).
    fn done(&self) -> bool {
        false
    }

    /// After the last tick (a final log line).
    fn stopped(&mut self, ticks: u64) {
        log::info!("stopped after {ticks} ticks");
    }
}

/// A node whose DDS event loop has ended stops with an error (exit code 1), so the launcher sees it.
fn dds_alive() -> anyhow::Result<()> {
    match crate::logging::dds_failure() {
        Some(why) => anyhow::bail!("DDS stopped working ({why}): exiting so that the launcher sees it"),
        None => Ok(()),
    }
}

/// [`NodeMain::between_ticks`] returns at least this long before the loop wakes for its deadline,
/// so that a late wake-up of its wait delays no tick.
const BETWEEN_TICKS_MARGIN: Duration = Duration::from_millis(1);

/// The whole `main` of a node binary.
pub fn run_node<N: NodeMain>() -> ExitCode {
    let setup = NodeSetup::from_args(N::NAME).map_err(anyhow::Error::from);
    if let Ok(setup) = &setup {
        // Before any thread starts: threads pick their malloc arena at their first allocation.
        crate::malloc::bound_retained_memory(setup.realtime.as_ref().is_none_or(|rt| rt.priority.is_none()));
    }
    match setup.and_then(run_with::<N>) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            log::error!("{e:#}");
            eprintln!("{}: {e:#}", N::NAME);
            ExitCode::FAILURE
        }
    }
}

/// Runs `N` with settings from elsewhere (a subcommand of a tool, a test) until it is asked to
/// stop or is done.
pub fn run_with<N: NodeMain>(mut setup: NodeSetup) -> anyhow::Result<()> {
    let sync_timeout = setup.params.millis("sync_timeout_ms", 100.0, 1.0, 10_000.0)?;
    let config = N::configure(&mut setup.params)?;
    setup.params.clone().finish()?;
    let mut shell = Shell::start(&setup)?;
    let mut node = N::connect(config, &mut shell.node)?;
    // After the DDS threads have started: only the tick thread (this one) gets the settings.
    let spin = setup.realtime.as_ref().map_or(Duration::ZERO, |rt| {
        rt.apply_logged();
        rt.spin()
    });
    let sim = shell.clock.is_sim();
    let sync_wait = if sim { sync_timeout } else { Duration::ZERO };
    let mut index = 0;
    let locked = setup.realtime.as_ref().is_some_and(|rt| rt.lock_memory);
    let mut trimmer = crate::malloc::Trimmer::new(crate::malloc::TRIM_PERIOD, locked);
    let trim = |trimmer: &mut crate::malloc::Trimmer| {
        if let Some(t) = trimmer.maybe_trim().filter(|t| t.longest && t.took > Duration::from_millis(1)) {
            log::info!("malloc_trim took {:.2} ms (longest so far)", t.took.as_secs_f64() * 1e3);
        }
    };
    match node.schedule(sim) {
        Schedule::Rate(hz) => {
            let mut rate = RateLoop::new(shell.clock.clone(), hz).with_spin(spin);
            while !shell.should_stop() && !node.done() {
                dds_alive()?;
                if let Some(budget) = rate.until_wake().and_then(|left| left.checked_sub(BETWEEN_TICKS_MARGIN)) {
                    node.between_ticks(budget);
                }
                let Some(tick) = rate.wait() else { continue };
                let now = if sim { tick.deadline } else { shell.clock.now().unwrap_or(tick.deadline) };
                node.tick(&Tick { now, index, sync_wait, rate: Some(&rate) });
                index += 1;
                trim(&mut trimmer);
            }
            if rate.overruns() > 0 {
                log::info!("{} overruns of the {hz} Hz loop", rate.overruns());
            }
        }
        Schedule::Events => {
            while !shell.should_stop() && !node.done() {
                dds_alive()?;
                // Bounded, so a stop request is seen while no event comes.
                let Some(now) = node.next_event(Duration::from_millis(50)) else { continue };
                node.tick(&Tick { now, index, sync_wait, rate: None });
                index += 1;
                trim(&mut trimmer);
            }
        }
    }
    node.stopped(index);
    Ok(())
}
