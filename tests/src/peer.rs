//! A DDS link with a participant in another process (`tests/bin/dds_peer.rs`) that a test may stop
//! and continue: whether the two still hear each other after a pause, within a DDS lease or
//! beyond it.

use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use abot_msgs::abot_msgs::msg::BehaviorState;
use abot_msgs::geometry_msgs::msg::Twist;
use abot_msgs::topics;
use abot_runtime::dds::create_node;
use abot_runtime::{Publisher, Subscription};

/// This test's side of the link: it publishes `/behavior/state` and reads the peer's `/cmd_vel`,
/// which carries how many of our states the peer heard and how many it sent.
pub struct PeerLink {
    child: Child,
    states: Publisher<BehaviorState>,
    peer: Subscription<Twist>,
    /// The newest (heard from us, sent) of the peer's.
    last: (f64, f64),
    _node: ros2_client::Node,
    _context: ros2_client::Context,
}

impl PeerLink {
    /// Starts the peer on `domain` (secured as `/operator` of `keystore` if given) and our side of
    /// the link on `context`.
    pub fn start(peer_binary: &Path, domain: u16, keystore: Option<&Path>, context: ros2_client::Context) -> PeerLink {
        abot_runtime::logging::init("peer_link");
        let mut command = Command::new(peer_binary);
        command.arg(domain.to_string());
        if let Some(keystore) = keystore {
            command.arg(keystore);
        }
        let child = command.spawn().expect("dds_peer");
        let mut node = create_node(&context, "/", "peer_link").expect("node");
        PeerLink {
            child,
            states: Publisher::on(&mut node, topics::BEHAVIOR_STATE).expect("writer"),
            peer: Subscription::on(&mut node, topics::CMD_VEL, 100).expect("reader"),
            last: (0.0, 0.0),
            _node: node,
            _context: context,
        }
    }

    /// Publishes our state every 20 ms for `duration`, taking what the peer sent meanwhile.
    fn exchange(&mut self, duration: Duration) {
        let until = Instant::now() + duration;
        while Instant::now() < until {
            self.states.publish(BehaviorState::default());
            if let Some(newest) = self.peer.drain().last() {
                self.last = (newest.linear.x, newest.linear.y);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// How long until both directions carry new samples (the peer heard more of ours, and we
    /// heard more of its) — None if not within `timeout`.
    pub fn flowing_within(&mut self, timeout: Duration) -> Option<Duration> {
        let start = Instant::now();
        let before = self.last;
        let mut heard_peer = None;
        while start.elapsed() < timeout {
            self.exchange(Duration::from_millis(20));
            if self.last.1 > before.1 && heard_peer.is_none() {
                heard_peer = Some(start.elapsed());
            }
            if self.last.0 > before.0 && self.last.1 > before.1 {
                return Some(start.elapsed());
            }
        }
        println!(
            "  not both ways within {timeout:?}: heard the peer after {heard_peer:?}; the peer's (heard from us, sent): \
             {before:?} then {:?}",
            self.last
        );
        None
    }

    /// Stops the peer (SIGSTOP) for `pause` while we go on publishing, then continues it.
    pub fn pause_peer(&mut self, pause: Duration) {
        self.signal(libc::SIGSTOP);
        self.exchange(pause);
        self.signal(libc::SIGCONT);
    }

    fn signal(&self, signal: i32) {
        // SAFETY: a signal to our own child, which is not reaped before drop.
        assert_eq!(unsafe { libc::kill(self.child.id() as i32, signal) }, 0, "kill({signal})");
    }
}

impl Drop for PeerLink {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Stops and continues the peer `rounds` times for `pause` each, and requires both directions to
/// carry samples again within `bound` of each continue; prints how long each took.
pub fn stopped_and_continued(mut link: PeerLink, pause: Duration, rounds: usize, bound: Duration) {
    let first = link.flowing_within(Duration::from_secs(15)).expect("no link with the peer within 15 s");
    println!("linked after {:.2} s", first.as_secs_f64());
    for round in 1..=rounds {
        link.pause_peer(pause);
        let again = link.flowing_within(bound.max(Duration::from_secs(10)));
        let ms = again.map(|d| (d.as_secs_f64() * 1e3).round());
        println!("stop {round} of {:.2} s: both ways again after {ms:?} ms", pause.as_secs_f64());
        assert!(
            again.is_some_and(|d| d <= bound),
            "stop {round} of {pause:?}: the link was not back within {bound:?}: {again:?}"
        );
    }
}
