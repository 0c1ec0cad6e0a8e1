//! DDS on loopback: a Rust → Python → Rust round trip carries every field intact, and a subscriber
//! rejects malformed samples with an error and keeps receiving good ones.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use abot_integration::peer::{self, PeerLink};
use abot_integration::{loopback_context, python_script, DomainLease};
use abot_msgs::abot_msgs::msg::LowState;
use abot_msgs::{RosMessage, Sample};
use abot_runtime::dds::create_node;
use abot_runtime::{qos, Publisher, Subscription};

/// Waits for a sample, republishing `probe` until discovery has matched both ends.
fn round_trip(publisher: &mut Publisher<LowState>, sub: &mut Subscription<LowState>, probe: &LowState) -> LowState {
    let deadline = Instant::now() + Duration::from_secs(30);
    while Instant::now() < deadline {
        publisher.publish(probe.clone());
        if let Some(reply) = sub.next_within(Duration::from_millis(100)) {
            return reply;
        }
    }
    panic!("no echo within 30 s");
}

#[test]
fn rust_python_rust_round_trip_keeps_every_field() {
    let lease = DomainLease::acquire().unwrap();
    let mut echo = python_script("tests/python/dds_echo.py")
        .args(["--type", "abot_msgs/LowState", "--sub", "/interop/ping", "--pub", "/interop/pong"])
        .env("ROS_DOMAIN_ID", lease.domain.to_string())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut ready = String::new();
    BufReader::new(echo.stdout.take().unwrap()).read_line(&mut ready).unwrap();
    assert_eq!(ready.trim(), "ready");

    let context = loopback_context(lease.domain);
    let mut node = create_node(&context, "/", "interop_test").unwrap();
    let mut publisher = Publisher::<LowState>::new(&mut node, "/interop/ping", qos::ros_default()).unwrap();
    let mut sub = Subscription::<LowState>::new(&mut node, "/interop/pong", qos::ros_default()).unwrap();
    let sent = LowState::sample(5);
    let mut reply = round_trip(&mut publisher, &mut sub, &sent);
    // Discovery probes may come back first; all are the same sample.
    while let Some(later) = sub.try_take() {
        reply = later;
    }
    assert_eq!(reply, sent);
    assert_eq!(sub.malformed(), 0);
    echo.kill().unwrap();
    echo.wait().unwrap();
}

/// A LowState cut short (a sender built with 11 motors where the type says 12), published under
/// LowState's DDS type name.
#[derive(Debug, serde::Serialize)]
struct ShortLowState {
    header: abot_msgs::std_msgs::msg::Header,
    seq: u32,
    motor_state: Vec<[f64; 4]>,
}

#[test]
fn malformed_samples_are_rejected_and_the_subscriber_keeps_running() {
    let lease = DomainLease::acquire().unwrap();
    // Subscriber and publishers in separate participants, as separate nodes would be.
    let reader_context = loopback_context(lease.domain);
    let mut reader_node = create_node(&reader_context, "/", "malformed_reader").unwrap();
    let mut sub = Subscription::<LowState>::new(&mut reader_node, "/malformed", qos::ros_default()).unwrap();
    let context = loopback_context(lease.domain);
    let mut node = create_node(&context, "/", "malformed_writer").unwrap();
    let mut good = Publisher::<LowState>::new(&mut node, "/malformed", qos::ros_default()).unwrap();
    let topic = node
        .create_topic(
            &ros2_client::Name::parse("/malformed").unwrap(),
            LowState::message_type_name(),
            &qos::ros_default(),
        )
        .unwrap();
    let bad: ros2_client::Publisher<ShortLowState> = node.create_publisher(&topic, Some(qos::ros_default())).unwrap();

    // Wait until the good publisher is matched, then interleave bad and good samples.
    let first = round_trip(&mut good, &mut sub, &LowState::sample(1));
    assert_eq!(first, LowState::sample(1));
    for k in 0..5u64 {
        bad.publish(ShortLowState { header: Default::default(), seq: 99, motor_state: vec![[1.0; 4]; 11] }).unwrap();
        good.publish(LowState::sample(10 + k));
    }
    let mut received = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    while received.len() < 5 && Instant::now() < deadline {
        if let Some(m) = sub.next_within(Duration::from_millis(100)) {
            if m != LowState::sample(1) {
                received.push(m);
            }
        }
    }
    // Samples of two writers need not interleave in order: let the rest of the bad ones land.
    std::thread::sleep(Duration::from_millis(500));
    assert!(sub.drain().is_empty());
    assert_eq!(received, (0..5).map(|k| LowState::sample(10 + k)).collect::<Vec<_>>());
    assert_eq!(sub.malformed(), 5, "every short sample is counted as rejected");
}

/// A latched topic (`/estop`: transient local, keep last 1) hands a node that joins late the
/// writer's current value and nothing older: a node restarted after an e-stop was sent and then
/// released must not latch it again, and one started while an e-stop is held must latch it.
/// (RustDDS handed late joiners the whole history, and to volatile readers too: our patch
/// tools/patches/rustdds-0.15.1-late-joiner-history.patch.)
#[test]
fn a_node_joining_late_gets_a_latched_topics_current_value_only() {
    use abot_msgs::std_msgs::msg::Bool;
    use abot_msgs::topics::ESTOP;
    let lease = DomainLease::acquire().unwrap();
    let context = loopback_context(lease.domain);
    let mut node = create_node(&context, "/", "estop_writer").unwrap();
    let mut estop = Publisher::<Bool>::on(&mut node, ESTOP).unwrap();
    // A node that is there all along, as the bridge is.
    let early_context = loopback_context(lease.domain);
    let mut early_node = create_node(&early_context, "/", "early_reader").unwrap();
    let mut early = Subscription::<Bool>::on(&mut early_node, ESTOP, 10).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut seen = None;
    while seen.is_none() && Instant::now() < deadline {
        estop.publish(Bool { data: true });
        seen = early.next_within(Duration::from_millis(100)).map(|b| b.data);
    }
    assert_eq!(seen, Some(true), "the first reader never matched");
    let late_join = |name: &str| {
        std::thread::sleep(Duration::from_millis(300));
        let context = loopback_context(lease.domain);
        let mut node = create_node(&context, "/", name).unwrap();
        let mut late = Subscription::<Bool>::on(&mut node, ESTOP, 10).unwrap();
        let mut got: Vec<bool> = late.next_within(Duration::from_secs(10)).map(|b| b.data).into_iter().collect();
        std::thread::sleep(Duration::from_millis(500));
        got.extend(late.drain().iter().map(|b| b.data));
        got
    };
    // Sent and released (true, true..., false): a late joiner sees the release only.
    estop.publish(Bool { data: false });
    let released = |sub: &mut Subscription<Bool>| {
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if sub.next_within(Duration::from_millis(100)).is_some_and(|b| !b.data) {
                return true;
            }
        }
        false
    };
    assert!(released(&mut early), "the release never reached the first reader");
    assert_eq!(late_join("after_release"), [false], "a released e-stop came back for a late joiner");
    // Held again: a late joiner sees it.
    estop.publish(Bool { data: true });
    assert_eq!(late_join("while_held"), [true], "a held e-stop was not seen by a late joiner");
}

/// What a reader joining a long-running reliable writer costs the writer and its other readers.
#[derive(Debug)]
struct JoinCost {
    /// Publishes refused (the reliable send window full) from the join on.
    refused: u64,
    /// The longest publish call from the join on, ms.
    worst_publish_ms: f64,
    /// The longest silence at the reader that was there all along, from the join on, ms.
    worst_gap_ms: f64,
    /// Samples the reader there all along missed, from the join on.
    lost: u64,
}

/// A writer of the bridge's relay topic (reliable, volatile, keep last 10) with one reader that is
/// there all along publishes `history` samples as fast as it can, then goes on at the motor rate
/// (200 Hz), for `settle` and then while a reader in a new participant joins, as a restarted node's
/// does; measured until the newcomer has had samples for a second. (RustDDS frees the samples its
/// readers have acknowledged every 6 s, holding the lock that writes take: a settle shorter than
/// that can meet the flood's cleaning, which stalled writes for 59–93 ms after 400,000 samples.)
fn reader_joins_after(history: u32, settle: Duration) -> JoinCost {
    use abot_msgs::topics::LOWSTATE;
    let lease = DomainLease::acquire().unwrap();
    let context = loopback_context(lease.domain);
    let mut node = create_node(&context, "/", "relay_writer").unwrap();
    let mut writer = Publisher::<LowState>::on(&mut node, LOWSTATE).unwrap();
    let early_context = loopback_context(lease.domain);
    let mut early_node = create_node(&early_context, "/", "early_reader").unwrap();
    let mut early = Subscription::<LowState>::on(&mut early_node, LOWSTATE, 10).unwrap();
    let mut sample = LowState::sample(3);
    sample.seq = 0;
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut newest = loop {
        assert!(Instant::now() < deadline, "the first reader never matched");
        sample.seq += 1;
        writer.publish(sample.clone());
        if let Some(s) = early.next_within(Duration::from_millis(50)) {
            break s.seq;
        }
    };
    // The history, as fast as the window allows, every sample acknowledged by the first reader.
    while sample.seq < history {
        sample.seq += 1;
        while !writer.publish(sample.clone()) {
            std::thread::sleep(Duration::from_millis(1));
        }
        while let Some(s) = early.try_take() {
            newest = s.seq;
        }
    }
    while newest < history {
        newest = early.next_within(Duration::from_secs(5)).expect("the history never arrived").seq;
    }
    let period = Duration::from_millis(5);
    let (settled, mut next) = (Instant::now() + settle, Instant::now());
    while Instant::now() < settled {
        sample.seq += 1;
        writer.publish(sample.clone());
        while let Some(s) = early.try_take() {
            newest = s.seq;
        }
        next += period;
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    let joined = std::thread::spawn(move || {
        let context = loopback_context(lease.domain);
        let mut node = create_node(&context, "/", "late_reader").unwrap();
        let mut late = Subscription::<LowState>::on(&mut node, LOWSTATE, 10).unwrap();
        late.next_within(Duration::from_secs(20)).expect("the late reader never got a sample");
        std::thread::sleep(Duration::from_secs(1));
        late.drain().len()
    });
    let mut cost = JoinCost { refused: 0, worst_publish_ms: 0.0, worst_gap_ms: 0.0, lost: 0 };
    let mut heard = Instant::now();
    while !joined.is_finished() {
        sample.seq += 1;
        let start = Instant::now();
        if !writer.publish(sample.clone()) {
            cost.refused += 1;
        }
        let took = start.elapsed().as_secs_f64() * 1e3;
        cost.worst_publish_ms = cost.worst_publish_ms.max(took);
        while let Some(s) = early.try_take() {
            cost.lost += u64::from(s.seq.saturating_sub(newest + 1));
            newest = s.seq;
            cost.worst_gap_ms = cost.worst_gap_ms.max(heard.elapsed().as_secs_f64() * 1e3);
            heard = Instant::now();
        }
        next += period;
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    assert!(joined.join().unwrap() > 0, "the late reader got nothing after its first sample");
    cost
}

/// A restarted node's reader must not hold up the bridge's relay: RustDDS counted every sample a
/// writer had ever sent against its send window until the newcomer's first acknowledgement (its
/// reply to a heartbeat, up to 100 ms later), and built the newcomer a set of every earlier
/// sequence number in its event loop, a cost that grew with the writer's age (in the 60-minute
/// soak the bridge's motor loop stalled up to 124 ms each time a node came back). Our patch
/// tools/patches/rustdds-0.15.1-volatile-joiner-owes-nothing.patch.
#[test]
fn a_reader_joining_a_long_running_writer_does_not_hold_it_up() {
    let cost = reader_joins_after(100_000, Duration::from_secs(1));
    println!("a reader joins after 100000 samples: {cost:?}");
    assert_eq!(cost.refused, 0, "publishes were refused while a reader joined: {cost:?}");
    assert_eq!(cost.lost, 0, "the reader there all along lost samples: {cost:?}");
}

/// The join's cost against the writer's age, printed (a benchmark: `cargo test --release -p
/// abot-integration --test dds_interop -- --ignored --nocapture join_cost`).
#[test]
#[ignore]
fn join_cost_against_writer_age() {
    for history in [1_000, 100_000, 400_000, 720_000] {
        println!("after {history:>7} samples: {:?}", reader_joins_after(history, Duration::from_millis(6500)));
    }
}

/// The clock the node shell's pause watch reads (`abot_runtime::dds::LONGEST_SILENCE`): a
/// running participant announces itself every period, well within what the watch allows, from its
/// first announcement on; a node held up longer is ended and restarted.
#[test]
fn a_running_participant_announces_itself_every_period() {
    let lease = DomainLease::acquire().unwrap();
    let context = loopback_context(lease.domain);
    let clock = context.domain_participant().announcement_clock();
    let start = Instant::now();
    while clock.last_announced().is_none() {
        assert!(start.elapsed() < Duration::from_secs(2), "no announcement within 2 s of the start");
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut announcements = std::collections::BTreeSet::new();
    let mut longest = Duration::ZERO;
    while start.elapsed() < Duration::from_secs(3) {
        let last = clock.last_announced().unwrap();
        announcements.insert(last);
        longest = longest.max(last.elapsed());
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(announcements.len() >= 4, "{} announcements in 3 s", announcements.len());
    assert!(
        abot_runtime::dds::unannounced(clock.last_announced(), Instant::now()).is_none()
            && longest < abot_runtime::dds::LONGEST_SILENCE,
        "unannounced for {longest:?}"
    );
}

/// A participant stopped (SIGSTOP) for as long as the node shell lets a node live through
/// (`abot_runtime::dds::LONGEST_PAUSE`) hears and is heard again at once when continued.
#[test]
fn a_participant_stopped_for_the_longest_pause_it_survives_is_heard_again_at_once() {
    let lease = DomainLease::acquire().unwrap();
    peer::stopped_and_continued(plain_link(&lease), abot_runtime::dds::LONGEST_PAUSE, 3, Duration::from_millis(500));
}

/// Why the node shell ends a node after a pause longer than `LONGEST_PAUSE`: RustDDS 0.15 does not
/// match a participant again once it has dropped it as lost (its lease ran out while it was stopped):
/// the rediscovered participant's endpoints are restored from its "attic" with no notice to the event
/// loop. A reproduction for upstream, not a contract of ours (README, DDS notes).
#[test]
#[ignore = "RustDDS 0.15 never matches a participant again once its lease has run out (README, DDS notes)"]
fn a_participant_stopped_longer_than_its_lease_is_matched_again_once_continued() {
    let lease = DomainLease::acquire().unwrap();
    let pause = abot_runtime::dds::PARTICIPANT_LEASE + Duration::from_secs(1);
    peer::stopped_and_continued(plain_link(&lease), pause, 3, Duration::from_secs(5));
}

/// A link without DDS Security with a `dds_peer` on the leased domain.
fn plain_link(lease: &DomainLease) -> PeerLink {
    PeerLink::start(Path::new(env!("CARGO_BIN_EXE_dds_peer")), lease.domain, None, loopback_context(lease.domain))
}
