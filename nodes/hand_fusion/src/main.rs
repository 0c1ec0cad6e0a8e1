//! hand_fusion node: the I/O shell around `HandFusionCore`, ticking at the decision rate. Takes
//! every camera's `/hand/landmarks` (the sim's cameras, or the robot's detector: any QoS) and
//! `/odom`, publishes `/hand/target` each tick and `/hand_fusion/status` at its declared rate.

use abot_msgs::abot_msgs::msg::{HandFusionStatus, HandLandmarks, HandTarget};
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::topics;
use abot_runtime::node_main::{every_nth, NodeMain, Schedule, Tick};
use abot_runtime::{run_node, DdsNode, Parameters, Publisher, Subscription};
use anyhow::Result;
use hand_fusion::{FusionConfig, HandFusionCore};

struct Fusion {
    core: HandFusionCore,
    rate_hz: f64,
    landmarks: Subscription<HandLandmarks>,
    odometry: Subscription<Odometry>,
    target: Publisher<HandTarget>,
    status: Publisher<HandFusionStatus>,
}

struct Config {
    core: HandFusionCore,
    rate_hz: f64,
}

impl NodeMain for Fusion {
    const NAME: &'static str = "hand_fusion";
    type Config = Config;

    fn configure(p: &mut Parameters) -> Result<Config> {
        let model = p.robot()?;
        let config: FusionConfig = p.get("fusion", FusionConfig::default())?;
        let core = HandFusionCore::new(&model, config, &p.frames().base)
            .map_err(|e| anyhow::anyhow!("parameter `fusion`: {e}"))?;
        Ok(Config { core, rate_hz: model.profile().rates.decision_hz })
    }

    fn connect(c: Config, node: &mut DdsNode) -> Result<Self> {
        Ok(Fusion {
            // Three cameras at 30 Hz: room for a few ticks of them.
            landmarks: Subscription::on(node, topics::HAND_LANDMARKS, 30)?,
            odometry: Subscription::on(node, topics::ODOM, 10)?,
            target: Publisher::on(node, topics::HAND_TARGET)?,
            status: Publisher::on(node, topics::HAND_FUSION_STATUS)?,
            core: c.core,
            rate_hz: c.rate_hz,
        })
    }

    fn schedule(&self, _sim_clock: bool) -> Schedule {
        Schedule::Rate(self.rate_hz)
    }

    fn tick(&mut self, tick: &Tick) {
        let core = &mut self.core;
        self.odometry.for_each(|odom| core.on_odometry(&odom));
        self.landmarks.for_each(|l| core.on_landmarks(&l));
        self.target.publish(core.step(tick.now));
        if tick.every(every_nth(self.rate_hz, &topics::HAND_FUSION_STATUS)) {
            let mut status = core.status().clone();
            status.inputs = vec![self.landmarks.stats(), self.odometry.stats()];
            self.status.publish(status);
        }
    }
}

fn main() -> std::process::ExitCode {
    run_node::<Fusion>()
}
