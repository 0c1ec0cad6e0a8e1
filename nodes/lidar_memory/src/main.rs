//! lidar_memory node: the I/O shell around `LidarMemory`. Takes LiDAR scans over iceoryx2 shared
//! memory (`msgs/shm.yaml`'s `lidar_scan`, from the sim or a driver; `source: shm`) or as
//! `sensor_msgs/PointCloud2` on a DDS topic (a driver's, or a bag's on replay; `source: points`),
//! and `/odom`; per scan it publishes `/lidar/height_map` and, with an encoder, `/lidar/latent`; a
//! downsampled copy of a shared-memory scan goes out as `/lidar/points` (for tools and the
//! recorder) at its own rate, and `/lidar_memory/status` at 10 Hz.

use std::path::Path;
use std::time::Instant;

use abot_msgs::abot_msgs::msg::{HeightMap, LidarLatent, LidarMemoryStatus};
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::sensor_msgs::msg::{PointCloud2, PointField};
use abot_msgs::time::{from_ros_time, to_ros_time};
use abot_msgs::{shm, topics};
use abot_policy::OnnxModel;
use abot_runtime::node_main::{every_nth, NodeMain, Schedule, Tick};
use abot_runtime::shm::{LidarPoint, ScanSubscriber};
use abot_runtime::{run_node, DdsNode, Nanos, Parameters, Publisher, Subscription};
use anyhow::{bail, Context, Result};
use lidar_memory::{LidarMemory, MemoryConfig, Placed, Scan};
use log::{error, info, warn};

/// How long the scan service may be missing before it is reported as an error.
const MISSING_GRACE_S: f64 = 2.0;

/// Where scans come from.
enum Source {
    Shm(ScanSubscriber),
    Points(Box<Subscription<PointCloud2>>),
}

struct Memory {
    source: Source,
    odometry: Subscription<Odometry>,
    status_pub: Publisher<LidarMemoryStatus>,
    rate_hz: f64,
    started: Option<Nanos>,
    reported_missing: bool,
    core: LidarMemory,
    out: Outputs,
}

/// What is published per scan.
struct Outputs {
    encoder: Option<Encoder>,
    height_map: Publisher<HeightMap>,
    latent: Publisher<LidarLatent>,
    points: Publisher<PointCloud2>,
    status: LidarMemoryStatus,
    points_every: u64,
    points_max: usize,
    odom_frame: String,
    /// When the core was handed the scans (or odometry) now being placed.
    since: Instant,
}

struct Encoder {
    model: OnnxModel,
    name: String,
    occupancy: Vec<f32>,
    ages: Vec<f32>,
}

struct Config {
    points_source: Option<String>,
    core: LidarMemory,
    encoder: Option<Encoder>,
    rate_hz: f64,
    points_every: u64,
    points_max: usize,
    odom_frame: String,
}

fn load_encoder(path: &Path, cfg: &MemoryConfig) -> Result<Encoder> {
    let model = OnnxModel::load(path).with_context(|| format!("parameter `encoder`: {}", path.display()))?;
    let spec = model.contract.memory.clone();
    let ok = model.contract.kind == "lidar_memory_encoder"
        && spec.as_ref().is_some_and(|m| {
            m.frames == cfg.frames
                && m.resolution_m == cfg.resolution_m
                && m.x_m == cfg.x_m
                && m.y_m == cfg.y_m
                && m.z_m == cfg.z_m
        });
    if !ok {
        bail!(
            "parameter `encoder`: {} is a `{}` model for the memory {:?}, not this node's {} frames of {} m over x {:?}, y {:?}, z {:?}",
            path.display(),
            model.contract.kind,
            spec,
            cfg.frames,
            cfg.resolution_m,
            cfg.x_m,
            cfg.y_m,
            cfg.z_m
        );
    }
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    Ok(Encoder { model, name, occupancy: Vec::new(), ages: Vec::new() })
}

impl NodeMain for Memory {
    const NAME: &'static str = "lidar_memory";
    type Config = Config;

    fn configure(p: &mut Parameters) -> Result<Config> {
        let model = p.robot()?;
        let core = lidar_memory::params::core(p, &model)?;
        let encoder_path: String = p.get("encoder", String::new())?;
        let source: String = p.get("source", "shm".to_string())?;
        let points_topic: String = p.get("points_topic", topics::LIDAR_POINTS.name.to_string())?;
        let points_source = match source.as_str() {
            "shm" => None,
            "points" => Some(points_topic),
            other => {
                bail!("parameter `source`: `{other}` is neither `shm` (iceoryx2) nor `points` (a PointCloud2 topic)")
            }
        };
        let points_hz = p.get_in_range("points_rate_hz", topics::LIDAR_POINTS.rate_hz.unwrap_or(2.0), 0.0, 50.0)?;
        let points_max = p.get_in_range("points_max", 8000.0, 100.0, 200_000.0)? as usize;
        let lidar = model.profile().lidar.clone().context("the robot profile has no `lidar` section")?;
        let encoder =
            if encoder_path.is_empty() { None } else { Some(load_encoder(Path::new(&encoder_path), core.config())?) };
        // 0: no point clouds. Else every n-th scan.
        // A PointCloud2 source is not echoed back out.
        let points_every = if points_hz > 0.0 && points_source.is_none() {
            (lidar.rate_hz / points_hz).round().max(1.0) as u64
        } else {
            0
        };
        Ok(Config {
            points_source,
            core,
            encoder,
            rate_hz: model.profile().rates.decision_hz,
            points_every,
            points_max,
            odom_frame: p.frames().odom.clone(),
        })
    }

    fn connect(c: Config, node: &mut DdsNode) -> Result<Self> {
        let (source, name) = match &c.points_source {
            None => {
                let domain = abot_runtime::dds::domain_id_from_env()?;
                let scans = ScanSubscriber::new(&shm::LIDAR_SCAN, domain, "lidar_memory")?;
                let name = format!("iceoryx2 service {}", scans.service());
                (Source::Shm(scans), name)
            }
            // A driver's (or a bag's) clouds, any QoS.
            Some(topic) => {
                (Source::Points(Box::new(Subscription::from_any(node, topic, 4)?)), format!("PointCloud2 on {topic}"))
            }
        };
        info!("scans from {name}");
        let status = LidarMemoryStatus { scan_source: name, scan_age_s: -1.0, ..Default::default() };
        Ok(Memory {
            source,
            odometry: Subscription::on(node, topics::ODOM, 20)?,
            status_pub: Publisher::on(node, topics::LIDAR_MEMORY_STATUS)?,
            rate_hz: c.rate_hz,
            started: None,
            reported_missing: false,
            core: c.core,
            out: Outputs {
                encoder: c.encoder,
                height_map: Publisher::on(node, topics::HEIGHT_MAP)?,
                latent: Publisher::on(node, topics::LIDAR_LATENT)?,
                points: Publisher::on(node, topics::LIDAR_POINTS)?,
                status,
                points_every: c.points_every,
                points_max: c.points_max,
                odom_frame: c.odom_frame,
                since: Instant::now(),
            },
        })
    }

    fn schedule(&self, _sim_clock: bool) -> Schedule {
        Schedule::Rate(self.rate_hz)
    }

    fn tick(&mut self, tick: &Tick) {
        let started = *self.started.get_or_insert(tick.now);
        let core = &mut self.core;
        self.odometry.for_each(|odom| match abot_robot::pose_of(&odom) {
            Some(pose) => {
                core.on_odometry(from_ros_time(&odom.header.stamp) as f64 * 1e-9, pose);
                Ok(())
            }
            None => Err("a non-finite pose".into()),
        });
        let out = &mut self.out;
        out.since = Instant::now();
        // A scan is placed once the odometry covers its sweep (the core holds a copy until then).
        match &mut self.source {
            // Each scan is read where it lies in shared memory (zero copy), then handed back.
            Source::Shm(scans) => {
                let polled = scans.poll(|header, points| {
                    let points = LidarPoint::as_xyz(points);
                    core.take_scan(header.stamp_ns, header.frame(), points, |c, scan, r| out.publish(c, scan, r));
                });
                if let Err(e) = polled {
                    error!("{e}");
                }
            }
            Source::Points(clouds) => {
                for cloud in clouds.drain() {
                    match lidar_memory::cloud::points_of(&cloud) {
                        Ok(points) => {
                            let stamp = from_ros_time(&cloud.header.stamp);
                            core.take_scan(stamp, &cloud.header.frame_id, &points, |c, scan, r| out.publish(c, scan, r))
                        }
                        Err(why) => out.refuse(&why.to_string()),
                    }
                }
            }
        }
        core.place_held(|c, scan, r| out.publish(c, scan, r));
        self.check_source(tick.now, started);
        if tick.every(every_nth(self.rate_hz, &topics::LIDAR_MEMORY_STATUS)) {
            let mut status = self.out.status.clone();
            status.header.stamp = to_ros_time(tick.now);
            status.source_connected = self.connected();
            status.frames = self.core.len() as u32;
            status.scan_age_s = self.core.newest_scan().map_or(-1.0, |t| tick.now as f64 * 1e-9 - t);
            status.inputs = vec![self.odometry.stats()];
            if let Source::Points(clouds) = &mut self.source {
                status.inputs.push(clouds.stats());
            }
            self.status_pub.publish(status);
        }
    }
}

impl Outputs {
    fn refuse(&mut self, why: &str) {
        self.status.rejected += 1;
        self.status.last_rejection = why.to_string();
        warn!("refused a scan ({} so far): {why}", self.status.rejected);
    }

    /// Publishes what the core made of a scan it placed, or counts its refusal.
    fn publish(&mut self, core: &LidarMemory, scan: Scan, placed: Placed) {
        let Scan { stamp_ns, t, points } = scan;
        let stats = match placed {
            Ok(stats) => stats,
            Err(why) => {
                self.refuse(&why.to_string());
                self.since = Instant::now();
                return;
            }
        };
        // With an encoder the kept frames are re-expressed once for both the map and its tensor.
        let map = match &mut self.encoder {
            Some(e) => core.height_map_and_tensor(t, &mut e.occupancy, &mut e.ages),
            None => core.height_map(t),
        }
        .expect("a scan was just taken");
        // From the scan's hand-over (or the previous scan's outputs): placing it and its map.
        self.status.update_ms_last = self.since.elapsed().as_secs_f64() * 1e3;
        self.status.scans += 1;
        self.status.points_last = stats.points as u32;
        self.status.voxels_last = stats.voxels as u32;
        self.height_map.publish(lidar_memory::layout::message(
            &map,
            stamp_ns,
            &self.odom_frame,
            core.config().ego_motion,
        ));
        if let Some(encoder) = &mut self.encoder {
            let start = Instant::now();
            let out = encoder.model.run(&[("memory", &encoder.occupancy), ("scan_age", &encoder.ages)]);
            self.status.encoder_ms_last = start.elapsed().as_secs_f64() * 1e3;
            match out {
                Ok(mut outputs) => {
                    let mut msg = LidarLatent { model: encoder.name.clone(), ..Default::default() };
                    msg.header.stamp = to_ros_time(stamp_ns);
                    msg.header.frame_id = self.odom_frame.clone();
                    msg.latent = outputs.remove("latent").unwrap_or_default();
                    self.latent.publish(msg);
                }
                Err(e) => error!("encoder: {e}"),
            }
        }
        if self.points_every > 0 && self.status.scans.is_multiple_of(self.points_every) {
            self.points.publish(point_cloud(points, stamp_ns, core.frame_id(), self.points_max));
        }
        self.since = Instant::now();
    }
}

impl Memory {
    fn connected(&mut self) -> bool {
        match &mut self.source {
            Source::Shm(scans) => scans.connected(),
            Source::Points(clouds) => clouds.stats().writers > 0,
        }
    }

    /// Says once, by name, that the scan source is missing, and once that it came.
    fn check_source(&mut self, now: Nanos, started: Nanos) {
        let connected = self.connected();
        if !connected && !self.reported_missing && (now - started) as f64 * 1e-9 > MISSING_GRACE_S {
            self.reported_missing = true;
            match &self.source {
                Source::Shm(scans) => error!(
                    "no LiDAR scans: iceoryx2 service `{}` is missing ({}); is the LiDAR driver running (the sim's `lidar.enabled`)? Retrying.",
                    scans.service(),
                    scans.last_error.clone().unwrap_or_else(|| "no publisher".into())
                ),
                Source::Points(clouds) => {
                    error!("no LiDAR scans: no writer on `{}` (PointCloud2); is the LiDAR driver running?", clouds.topic())
                }
            }
        } else if connected && self.reported_missing {
            self.reported_missing = false;
            info!("LiDAR scans from {} now", self.out.status.scan_source);
        }
    }
}

/// A `PointCloud2` of x, y, z float32 (little-endian) of at most `max` of the points (every k-th).
fn point_cloud(points: &[[f32; 3]], stamp_ns: i64, frame: &str, max: usize) -> PointCloud2 {
    let stride = points.len().div_ceil(max.max(1)).max(1);
    let mut data = Vec::with_capacity(points.len() / stride * 12 + 12);
    for p in points.iter().step_by(stride) {
        for v in p {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    let n = (data.len() / 12) as u32;
    let field =
        |name: &str, offset: u32| PointField { name: name.into(), offset, datatype: PointField::FLOAT32, count: 1 };
    let mut msg = PointCloud2 {
        height: 1,
        width: n,
        fields: vec![field("x", 0), field("y", 4), field("z", 8)],
        is_bigendian: false,
        point_step: 12,
        row_step: 12 * n,
        data,
        is_dense: true,
        ..Default::default()
    };
    msg.header.stamp = to_ros_time(stamp_ns);
    msg.header.frame_id = frame.to_string();
    msg
}

fn main() -> std::process::ExitCode {
    run_node::<Memory>()
}
