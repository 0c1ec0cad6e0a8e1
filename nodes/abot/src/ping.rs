//! Echo and ping nodes: the smallest real DDS nodes, used by the latency benchmark and by the
//! launcher's own tests.

use abot_msgs::topics;
use std::collections::HashMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use abot_msgs::abot_msgs::msg::LowState;
use abot_runtime::node_main::{run_with, NodeMain, Schedule, Tick};
use abot_runtime::time::{monotonic_ns, to_ros_time, Nanos};
use abot_runtime::{qos, DdsNode, NodeFile, NodeSetup, Parameters, Publisher, RateLoop, Shell, Subscription};
use anyhow::{bail, Context as _, Result};

fn setup(params: Option<PathBuf>, default_name: &str) -> Result<NodeSetup> {
    let file = match params {
        Some(path) => NodeSetup::read_file(&path)?,
        None => NodeFile::loopback(default_name),
    };
    Ok(NodeSetup::from_node_file(file)?)
}

/// `abot echo`: sends every sample of `sub_topic` back on `pub_topic` — the smallest node of the
/// design, a `NodeMain` like every node.
pub struct Echo {
    sub: Subscription<LowState>,
    publisher: Publisher<LowState>,
    pending: Option<LowState>,
    echoed: u64,
    /// Stop after this many (0: never).
    count: u64,
}

/// From, to, and how many samples (0: no end).
pub struct EchoConfig(String, String, u64);

impl NodeMain for Echo {
    const NAME: &'static str = "echo";
    type Config = EchoConfig;

    fn configure(p: &mut Parameters) -> Result<EchoConfig> {
        let sub_topic = p.get("sub_topic", topics::PING.name.to_string())?;
        Ok(EchoConfig(sub_topic, p.get("pub_topic", topics::PONG.name.to_string())?, p.get("count", 0)?))
    }

    fn connect(EchoConfig(from, to, count): EchoConfig, node: &mut DdsNode) -> Result<Self> {
        log::info!("echoing {from} -> {to}");
        let sub = Subscription::new(node, &from, qos::ros_default())?;
        let publisher = Publisher::new(node, &to, qos::ros_default())?;
        Ok(Echo { sub, publisher, pending: None, echoed: 0, count })
    }

    fn schedule(&self, _sim_clock: bool) -> Schedule {
        Schedule::Events
    }

    fn next_event(&mut self, timeout: Duration) -> Option<Nanos> {
        self.pending = Some(self.sub.next_within(timeout)?);
        Some(monotonic_ns())
    }

    fn tick(&mut self, _tick: &Tick) {
        if let Some(message) = self.pending.take() {
            self.publisher.publish(message);
            self.echoed += 1;
        }
    }

    fn done(&self) -> bool {
        self.count > 0 && self.echoed >= self.count
    }

    fn stopped(&mut self, _ticks: u64) {
        log::info!("echoed {} samples, rejected {} malformed", self.echoed, self.sub.malformed());
    }
}

pub fn echo_main(params: Option<PathBuf>) -> Result<ExitCode> {
    run_with::<Echo>(setup(params, Echo::NAME)?)?;
    Ok(ExitCode::SUCCESS)
}

/// Round-trip times of one ping run.
pub struct PingResult {
    pub sent: u64,
    pub rtts_ns: Vec<i64>,
}

/// Sends at `rate_hz` on absolute deadlines for `seconds` (0 = until shutdown), timing echoes by
/// sequence number. Waits up to `discovery_timeout` for the first echo before timing starts.
pub fn run_pinger(
    shell: &mut Shell,
    sub_topic: &str,
    pub_topic: &str,
    rate_hz: f64,
    seconds: f64,
) -> Result<PingResult> {
    let mut publisher = Publisher::<LowState>::new(&mut shell.node, pub_topic, qos::ros_default())?;
    let mut sub = Subscription::<LowState>::new(&mut shell.node, sub_topic, qos::ros_default())?;
    // Discovery: ping until an echo comes back.
    let discovery_deadline = monotonic_ns() + 20_000_000_000;
    let mut probe = LowState::default();
    loop {
        probe.seq = u32::MAX;
        publisher.publish(probe.clone());
        if sub.next_within(Duration::from_millis(50)).is_some() {
            break;
        }
        if shell.should_stop() {
            return Ok(PingResult { sent: 0, rtts_ns: Vec::new() });
        }
        if monotonic_ns() > discovery_deadline {
            bail!("no echo on {sub_topic} within 20 s of publishing on {pub_topic}: is the echo node running on the same ROS_DOMAIN_ID?");
        }
    }
    std::thread::sleep(Duration::from_millis(200));
    sub.drain();
    log::info!("echo found; timing at {rate_hz} Hz");
    let mut rate = RateLoop::new(shell.clock.clone(), rate_hz);
    let mut in_flight: HashMap<u32, i64> = HashMap::new();
    let mut rtts = Vec::new();
    let mut sent = 0u64;
    let end = (seconds > 0.0).then(|| monotonic_ns() + (seconds * 1e9) as i64);
    while !shell.should_stop() && end.is_none_or(|e| monotonic_ns() < e) {
        let Some(tick) = rate.wait() else { continue };
        let mut message = LowState { seq: sent as u32, ..Default::default() };
        let now = monotonic_ns();
        message.header.stamp = to_ros_time(now);
        in_flight.insert(message.seq, now);
        publisher.publish(message);
        sent += 1;
        // Take echoes as they arrive until shortly before the next deadline, stamping each on arrival.
        let listen_until = tick.deadline + rate.period() - 300_000;
        while let Some(remaining) = Some(listen_until - monotonic_ns()).filter(|r| *r > 0) {
            let Some(echo) = sub.next_within(Duration::from_nanos(remaining as u64)) else { break };
            if let Some(t0) = in_flight.remove(&echo.seq) {
                rtts.push(monotonic_ns() - t0);
                if rtts.len() == 1 {
                    log::info!("first round trip {:.1} us", rtts[0] as f64 / 1e3);
                }
            }
        }
    }
    // Collect the stragglers.
    let grace = monotonic_ns() + 200_000_000;
    while !in_flight.is_empty() && monotonic_ns() < grace {
        if let Some(echo) = sub.next_within(Duration::from_millis(20)) {
            if let Some(t0) = in_flight.remove(&echo.seq) {
                rtts.push(monotonic_ns() - t0);
            }
        }
    }
    Ok(PingResult { sent, rtts_ns: rtts })
}

pub fn ping_main(params: Option<PathBuf>) -> Result<ExitCode> {
    let mut setup = setup(params, "ping")?;
    let sub_topic: String = setup.params.get("sub_topic", topics::PONG.name.to_string())?;
    let pub_topic: String = setup.params.get("pub_topic", topics::PING.name.to_string())?;
    let rate_hz = setup.params.get_in_range("rate_hz", 200.0, 0.1, 10_000.0)?;
    let seconds = setup.params.get_in_range("seconds", 0.0, 0.0, 86_400.0)?;
    setup.params.clone().finish()?;
    let mut shell = Shell::start(&setup)?;
    let result = run_pinger(&mut shell, &sub_topic, &pub_topic, rate_hz, seconds).context("ping")?;
    let summary = abot_runtime::rate::summarize(result.rtts_ns.iter().copied());
    log::info!(
        "sent {}, echoed {}, round trip median {:.1} us, p99 {:.1} us",
        result.sent,
        result.rtts_ns.len(),
        summary.p50 as f64 / 1e3,
        summary.p99 as f64 / 1e3
    );
    if result.sent > 0 && result.rtts_ns.is_empty() {
        bail!("no echo came back");
    }
    Ok(ExitCode::SUCCESS)
}
