//! hand_fusion node: the I/O shell around `HandFusionCore`, ticking at the decision rate. Takes
//! every camera's `/hand/landmarks` (the sim's cameras, or the robot's detector: any QoS) and
//! `/odom`, publishes `/hand/target` each tick and `/hand_fusion/status` at its declared rate.
//! With `lidar_depth` (on when the robot has a LiDAR) it also reads the LiDAR's scans from shared
//! memory (`msgs/shm.yaml`'s `lidar_scan`, beside `lidar_memory`) for the depth of a hand one camera
//! sees; without scans it goes on with triangulation and the hand's size.

use abot_msgs::abot_msgs::msg::{HandFusionStatus, HandLandmarks, HandTarget};
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::shm;
use abot_msgs::topics;
use abot_runtime::node_main::{every_nth, NodeMain, Schedule, Tick};
use abot_runtime::shm::{LidarPoint, ScanSubscriber};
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
    /// The LiDAR's scans and its link (the frame they must be in), with `lidar_depth`.
    scans: Option<(ScanSubscriber, String)>,
    scans_seen: bool,
}

struct Config {
    core: HandFusionCore,
    rate_hz: f64,
    lidar_link: Option<String>,
}

impl NodeMain for Fusion {
    const NAME: &'static str = "hand_fusion";
    type Config = Config;

    fn configure(p: &mut Parameters) -> Result<Config> {
        let model = p.robot()?;
        let config: FusionConfig = p.get("fusion", FusionConfig::default())?;
        let core = HandFusionCore::new(&model, config, &p.frames().base)
            .map_err(|e| anyhow::anyhow!("parameter `fusion`: {e}"))?;
        let link = model.profile().lidar.as_ref().map(|l| l.link.clone());
        let lidar_depth: bool = p.get("lidar_depth", link.is_some())?;
        if lidar_depth && link.is_none() {
            anyhow::bail!("parameter `lidar_depth`: the robot profile has no LiDAR");
        }
        Ok(Config { core, rate_hz: model.profile().rates.decision_hz, lidar_link: link.filter(|_| lidar_depth) })
    }

    fn connect(c: Config, node: &mut DdsNode) -> Result<Self> {
        Ok(Fusion {
            // Three cameras at 30 Hz: room for a few ticks of them.
            landmarks: Subscription::on(node, topics::HAND_LANDMARKS, 30)?,
            odometry: Subscription::on(node, topics::ODOM, 10)?,
            target: Publisher::on(node, topics::HAND_TARGET)?,
            status: Publisher::on(node, topics::HAND_FUSION_STATUS)?,
            scans: match c.lidar_link {
                Some(link) => {
                    let domain = abot_runtime::dds::domain_id_from_env()?;
                    Some((ScanSubscriber::new(&shm::LIDAR_SCAN, domain, "hand_fusion")?, link))
                }
                None => None,
            },
            scans_seen: false,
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
        if let Some((scans, link)) = &mut self.scans {
            let polled = scans.poll(|header, points| {
                let taken = if header.frame() == link.as_str() {
                    core.on_scan(header.stamp_ns, LidarPoint::as_xyz(points))
                } else {
                    Err(format!("a scan in frame `{}`, not the LiDAR's `{link}`", header.frame()))
                };
                if let Err(why) = taken {
                    log::warn!("LiDAR scan not used for depth: {why}");
                }
            });
            match polled {
                Ok(n) if n > 0 && !self.scans_seen => {
                    self.scans_seen = true;
                    log::info!("LiDAR depth from iceoryx2 service {}", scans.service());
                }
                Ok(_) => {}
                Err(e) => log::warn!("{e}"),
            }
        }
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
