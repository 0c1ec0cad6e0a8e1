//! A DDS participant in a process of its own, for tests that stop and continue it (SIGSTOP,
//! SIGCONT) without the node shell's pause watch, which would end it: it publishes `/cmd_vel` every
//! 20 ms with `linear.x` the number of `/behavior/state` samples it has heard and `linear.y` its own
//! count, so that a test reads both directions of the link from one topic.
//!
//! `dds_peer DOMAIN [KEYSTORE]`: loopback on DOMAIN; with KEYSTORE, secured as `/operator`.

use std::path::Path;
use std::time::Duration;

use abot_msgs::abot_msgs::msg::BehaviorState;
use abot_msgs::geometry_msgs::msg::{Twist, Vector3};
use abot_msgs::topics;
use abot_runtime::dds::create_node;
use abot_runtime::{Publisher, Subscription};

fn main() {
    abot_runtime::logging::init("dds_peer");
    let mut args = std::env::args().skip(1);
    let domain: u16 = args.next().and_then(|d| d.parse().ok()).expect("usage: dds_peer DOMAIN [KEYSTORE]");
    let context = match args.next() {
        Some(keystore) => abot_integration::secure_context(domain, Path::new(&keystore), "/operator"),
        None => abot_integration::loopback_context(domain),
    };
    let mut node = create_node(&context, "/", "dds_peer").expect("node");
    let mut publisher = Publisher::<Twist>::on(&mut node, topics::CMD_VEL).expect("writer");
    let mut states = Subscription::<BehaviorState>::on(&mut node, topics::BEHAVIOR_STATE, 100).expect("reader");
    let (mut heard, mut sent) = (0u64, 0u64);
    loop {
        heard += states.drain().len() as u64;
        sent += 1;
        publisher.publish(Twist { linear: Vector3 { x: heard as f64, y: sent as f64, z: 0.0 }, ..Default::default() });
        std::thread::sleep(Duration::from_millis(20));
    }
}
