//! `abot_py`: the node cores as a Python module, so that training computes observations, actions
//! and its teacher's labels with the code the graph runs (issue: one observation and action code
//! for training and deployment).
//!
//! Each core is configured from a launch config's node entry by the node's own parameter reading,
//! and every message crosses in the graph's wire format (a DDS payload: CDR with its header), so a
//! field's layout or a joint's order cannot differ between the two sides. The Python side packs
//! and unpacks them with `abot_msgs_py`, the sim node's messages.

use std::path::Path;

use abot_msgs::abot_msgs::msg::{BehaviorState, HeightMap, JointTargets, LowState, MotionReference};
use abot_msgs::geometry_msgs::msg::{Twist, Vector3};
use abot_msgs::time::Nanos;
use abot_msgs::{decode, encode, RosMessage};
use abot_robot::tf::Frames;
use abot_runtime::Parameters;
use lidar_memory::LidarMemory;
use motion_tracker::tracker::TrackerCore;
use motor_bridge::BridgeCore;
use perceptive_locomotion::LocomotionCore;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyBytes;
use serde_yaml::Value;

fn error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The parameters of node `node` in the launch config at `launch`, with `overrides` (a JSON
/// object) laid over them, as the launcher hands them to the node.
fn parameters(launch: &str, node: &str, overrides: Option<&str>) -> PyResult<Parameters> {
    let text = std::fs::read_to_string(Path::new(launch)).map_err(|e| error(format!("{launch}: {e}")))?;
    let config: Value = serde_yaml::from_str(&text).map_err(|e| error(format!("{launch}: {e}")))?;
    let entry = config
        .get("nodes")
        .and_then(Value::as_sequence)
        .and_then(|nodes| nodes.iter().find(|n| n.get("name").and_then(Value::as_str) == Some(node)))
        .ok_or_else(|| error(format!("{launch}: no node `{node}`")))?;
    let mut params = match entry.get("params") {
        Some(Value::Mapping(map)) => map.clone(),
        None | Some(Value::Null) => serde_yaml::Mapping::new(),
        Some(other) => return Err(error(format!("{launch}: node `{node}`: `params` is not a mapping: {other:?}"))),
    };
    if let Some(json) = overrides {
        let extra: serde_json::Map<String, serde_json::Value> =
            serde_json::from_str(json).map_err(|e| error(format!("overrides: {e}")))?;
        for (key, value) in extra {
            let value = serde_yaml::to_value(value).map_err(error)?;
            params.insert(Value::String(key), value);
        }
    }
    let frames: Frames = match config.get("frames") {
        Some(f) => serde_yaml::from_value(f.clone()).map_err(|e| error(format!("{launch}: frames: {e}")))?,
        None => Frames::default(),
    };
    Ok(Parameters::new(node, &Value::Mapping(params)).map_err(error)?.with_frames(frames))
}

fn decoded<M: RosMessage>(payload: &[u8]) -> PyResult<M> {
    decode::<M>(payload).map_err(error)
}

fn encoded<'py, M: RosMessage>(py: Python<'py>, message: &M) -> PyResult<Bound<'py, PyBytes>> {
    Ok(PyBytes::new(py, &encode(message).map_err(error)?))
}

/// The motor bridge's core (`motor_bridge`): arbiter commands in, the robot's `LowCmd` out, robot
/// state relayed in URDF order.
#[pyclass(unsendable)]
struct Bridge {
    core: BridgeCore,
}

#[pymethods]
impl Bridge {
    #[new]
    #[pyo3(signature = (launch, node = "motor_bridge", overrides = None))]
    fn new(launch: &str, node: &str, overrides: Option<&str>) -> PyResult<Self> {
        let mut p = parameters(launch, node, overrides)?;
        let model = p.robot().map_err(error)?;
        let config = motor_bridge::params::config(&mut p, &model).map_err(error)?;
        Ok(Bridge { core: BridgeCore::new(&model, config).map_err(error)? })
    }

    /// A `JointTargets` payload from the arbiter at `now_ns`; a refused one raises with the reason.
    fn command(&mut self, targets: &[u8], now_ns: Nanos) -> PyResult<()> {
        self.core.on_command(&decoded::<JointTargets>(targets)?, now_ns).map_err(error)
    }

    /// One motor tick at `now_ns` with the robot's `LowState` payload that arrived since the last
    /// (None: none did): the `LowCmd` payload for the robot, and the state in URDF order (None
    /// without a new one), what the bridge publishes on `/motor_bridge/lowstate`.
    #[pyo3(signature = (now_ns, state = None))]
    fn tick<'py>(
        &mut self,
        py: Python<'py>,
        now_ns: Nanos,
        state: Option<&[u8]>,
    ) -> PyResult<(Bound<'py, PyBytes>, Option<Bound<'py, PyBytes>>)> {
        let state = state.map(decoded::<LowState>).transpose()?;
        let out = self.core.tick(now_ns, state.as_ref());
        let relay = out.lowstate_urdf.as_ref().map(|s| encoded(py, s)).transpose()?;
        Ok((encoded(py, &out.lowcmd)?, relay))
    }

    /// Joint names in URDF order.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.core.joint_names().to_vec()
    }
}

/// The locomotion runner's core (`perceptive_locomotion`): robot state, velocity commands and the
/// arbiter's state in, joint targets out, with the backend its parameters choose.
#[pyclass(unsendable)]
struct Runner {
    core: LocomotionCore,
    rate_hz: f64,
}

#[pymethods]
impl Runner {
    #[new]
    #[pyo3(signature = (launch, node = "perceptive_locomotion", overrides = None))]
    fn new(launch: &str, node: &str, overrides: Option<&str>) -> PyResult<Self> {
        let mut p = parameters(launch, node, overrides)?;
        let (core, rate_hz) = perceptive_locomotion::params::core(&mut p).map_err(error)?;
        Ok(Runner { core, rate_hz })
    }

    /// A relayed robot state (`/motor_bridge/lowstate` payload) received at `now_ns`.
    fn lowstate(&mut self, state: &[u8], now_ns: Nanos) -> PyResult<()> {
        self.core.on_lowstate(decoded::<LowState>(state)?, now_ns);
        Ok(())
    }

    /// `/cmd_vel` (v_x, v_y, yaw rate) at `now_ns`; a refused one raises with the reason.
    fn cmd_vel(&mut self, vx: f64, vy: f64, yaw_rate: f64, now_ns: Nanos) -> PyResult<()> {
        let twist =
            Twist { linear: Vector3 { x: vx, y: vy, z: 0.0 }, angular: Vector3 { x: 0.0, y: 0.0, z: yaw_rate } };
        self.core.on_cmd_vel(&twist, now_ns).map_err(error)
    }

    /// The arbiter's state (`/behavior/state` payload).
    fn behavior(&mut self, state: &[u8]) -> PyResult<()> {
        self.core.on_behavior_state(&decoded::<BehaviorState>(state)?);
        Ok(())
    }

    /// A height map (`/lidar/height_map` payload, in the odometry frame); a refused one raises
    /// with the reason.
    fn height_map(&mut self, map: &[u8]) -> PyResult<()> {
        self.core.on_height_map(decoded::<HeightMap>(map)?).map_err(error)
    }

    /// One runner tick at `now_ns`: the `JointTargets` payload, or None (no fresh state, or the
    /// backend failed: see `last_error`).
    fn step<'py>(&mut self, py: Python<'py>, now_ns: Nanos) -> PyResult<Option<Bound<'py, PyBytes>>> {
        self.core.step(now_ns).map(|out| encoded(py, &out.targets)).transpose()
    }

    /// The base's estimated pose in the odometry frame, as `/odom` gives it: (x, y, z, qw, qx, qy,
    /// qz), or None before the first robot state.
    fn odometry_pose(&self) -> Option<(f64, f64, f64, f64, f64, f64, f64)> {
        self.core.estimate().map(|e| {
            let (p, q) = (&e.position, e.orientation.quaternion());
            (p.x, p.y, p.z, q.w, q.i, q.j, q.k)
        })
    }

    /// What a learned backend's last step fed its network (None for the `gait` backend).
    fn observation(&self) -> Option<Vec<f32>> {
        self.core.observation()
    }

    /// The newest backend error, empty if none.
    #[getter]
    fn last_error(&self) -> String {
        self.core.last_backend_error.clone()
    }

    /// The runner's rate (the robot profile's decision rate), Hz.
    #[getter]
    fn rate_hz(&self) -> f64 {
        self.rate_hz
    }
}

/// The LiDAR memory's core (`lidar_memory`): the base's odometry and the LiDAR's scans in, height
/// maps out (`/lidar/height_map`), configured by the node's parameters.
#[pyclass(unsendable)]
struct Memory {
    core: LidarMemory,
    odom_frame: String,
}

#[pymethods]
impl Memory {
    #[new]
    #[pyo3(signature = (launch, node = "lidar_memory", overrides = None))]
    fn new(launch: &str, node: &str, overrides: Option<&str>) -> PyResult<Self> {
        let mut p = parameters(launch, node, overrides)?;
        let model = p.robot().map_err(error)?;
        let core = lidar_memory::params::core(&mut p, &model).map_err(error)?;
        Ok(Memory { core, odom_frame: p.frames().odom.clone() })
    }

    /// The base's pose in the odometry frame at `t_s` (what `/odom` carries): x, y, z, qw, qx, qy,
    /// qz.
    fn odometry(&mut self, t_s: f64, pose: (f64, f64, f64, f64, f64, f64, f64)) -> bool {
        let (x, y, z, w, i, j, k) = pose;
        let rotation = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, i, j, k));
        self.core.on_odometry(t_s, nalgebra::Isometry3::from_parts(nalgebra::Translation3::new(x, y, z), rotation))
    }

    /// A scan captured at `stamp_ns` in the LiDAR's frame `frame`, its points as little-endian
    /// float32 x, y, z, placed now: the height map's payload; a refused scan raises with the reason.
    fn scan<'py>(
        &mut self,
        py: Python<'py>,
        stamp_ns: Nanos,
        frame: &str,
        points: &[u8],
    ) -> PyResult<Bound<'py, PyBytes>> {
        let xyz = xyz_points(points)?;
        let t = stamp_ns as f64 * 1e-9;
        self.core.on_scan(t, frame, &xyz).map_err(error)?;
        let map = self.core.height_map(t).ok_or_else(|| error("no height map after a scan"))?;
        encoded(py, &self.message(&map, stamp_ns))
    }

    /// A scan as the node takes it (as for `scan`): placed once the odometry covers its sweep, held
    /// until then. The scans placed or refused now, in order: (stamp_ns, the height map's payload
    /// or None, None or why it was refused).
    fn take_scan<'py>(
        &mut self,
        py: Python<'py>,
        stamp_ns: Nanos,
        frame: &str,
        points: &[u8],
    ) -> PyResult<Outcomes<'py>> {
        let xyz = xyz_points(points)?;
        let mut done = Vec::new();
        self.core.take_scan(stamp_ns, frame, &xyz, |core, scan, placed| done.push(outcome(core, scan, placed)));
        self.encode(py, done)
    }

    /// The held scans the odometry given since now covers, placed (as for `take_scan`).
    fn place_held<'py>(&mut self, py: Python<'py>) -> PyResult<Outcomes<'py>> {
        let mut done = Vec::new();
        self.core.place_held(|core, scan, placed| done.push(outcome(core, scan, placed)));
        self.encode(py, done)
    }
}

/// What `Memory.take_scan` and `Memory.place_held` give per scan.
type Outcomes<'py> = Vec<(Nanos, Option<Bound<'py, PyBytes>>, Option<String>)>;

/// A scan placed (its height map) or refused (why), as the core handed it over.
fn outcome(
    core: &LidarMemory,
    scan: lidar_memory::Scan,
    placed: lidar_memory::Placed,
) -> (Nanos, Result<lidar_memory::HeightMap, String>) {
    let map = placed
        .map_err(|why| why.to_string())
        .and_then(|_| core.height_map(scan.t).ok_or_else(|| "no height map after a scan".to_string()));
    (scan.stamp_ns, map)
}

impl Memory {
    fn message(&self, map: &lidar_memory::HeightMap, stamp_ns: Nanos) -> HeightMap {
        lidar_memory::layout::message(map, stamp_ns, &self.odom_frame, self.core.config().ego_motion)
    }

    fn encode<'py>(
        &self,
        py: Python<'py>,
        done: Vec<(Nanos, Result<lidar_memory::HeightMap, String>)>,
    ) -> PyResult<Outcomes<'py>> {
        done.into_iter()
            .map(|(stamp_ns, map)| match map {
                Ok(map) => Ok((stamp_ns, Some(encoded(py, &self.message(&map, stamp_ns))?), None)),
                Err(why) => Ok((stamp_ns, None, Some(why))),
            })
            .collect()
    }
}

/// Little-endian float32 x, y, z triples.
fn xyz_points(points: &[u8]) -> PyResult<Vec<[f32; 3]>> {
    if !points.len().is_multiple_of(12) {
        return Err(error(format!("{} bytes are not whole x, y, z float32 points", points.len())));
    }
    Ok(points
        .chunks_exact(12)
        .map(|c| std::array::from_fn(|k| f32::from_le_bytes(c[4 * k..4 * k + 4].try_into().expect("4 bytes"))))
        .collect())
}

/// The motion tracker's core (`motion_tracker`): robot state, the arbiter's state and clip
/// requests in, joint targets out, with the backend its parameters choose.
#[pyclass(unsendable)]
struct Tracker {
    core: TrackerCore,
}

/// The flow backend's inputs of one tick: (window, history, proprio, reference).
type FlowInputs = (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>);

#[pymethods]
impl Tracker {
    #[new]
    #[pyo3(signature = (launch, node = "motion_tracker", overrides = None))]
    fn new(launch: &str, node: &str, overrides: Option<&str>) -> PyResult<Self> {
        let mut p = parameters(launch, node, overrides)?;
        Ok(Tracker { core: motion_tracker::params::core(&mut p).map_err(error)? })
    }

    /// A relayed robot state (`/motor_bridge/lowstate` payload) received at `now_ns`.
    fn lowstate(&mut self, state: &[u8], now_ns: Nanos) -> PyResult<()> {
        self.core.on_lowstate(decoded::<LowState>(state)?, now_ns);
        Ok(())
    }

    /// The arbiter's state (`/behavior/state` payload).
    fn behavior(&mut self, state: &[u8]) -> PyResult<()> {
        self.core.on_behavior_state(&decoded::<BehaviorState>(state)?);
        Ok(())
    }

    /// Plays the library clip `name` from `now_ns`; an unknown one raises with the reason.
    fn play(&mut self, name: &str, now_ns: Nanos) -> PyResult<()> {
        let request = MotionReference { name: name.to_string(), ..Default::default() };
        self.core.on_request(request, now_ns).map_err(error)
    }

    /// One tick at `now_ns`: the `JointTargets` payload, or None (no fresh state, or the backend
    /// failed: see `last_error`).
    fn step<'py>(&mut self, py: Python<'py>, now_ns: Nanos) -> PyResult<Option<Bound<'py, PyBytes>>> {
        self.core.step(now_ns).map(|t| encoded(py, &t)).transpose()
    }

    /// What the flow backend's last step fed its networks: (window, history, proprio, reference);
    /// None for the `reference` backend.
    fn flow_inputs(&self) -> Option<FlowInputs> {
        self.core.flow_inputs().map(|i| (i.window.clone(), i.history.clone(), i.proprio.clone(), i.reference.clone()))
    }

    /// The last tick's `TrackingStatus` payload (clip, frame, progress, done).
    fn status<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        encoded(py, self.core.status())
    }

    /// The library's clip names and durations, s.
    #[getter]
    fn clips(&self) -> Vec<(String, f64)> {
        self.core.library().clips.values().map(|c| (c.name.clone(), c.duration())).collect()
    }

    /// The newest error, empty if none.
    #[getter]
    fn last_error(&self) -> String {
        self.core.last_error.clone()
    }
}

#[pymodule]
fn abot_py(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Bridge>()?;
    m.add_class::<Runner>()?;
    m.add_class::<Tracker>()?;
    m.add_class::<Memory>()?;
    Ok(())
}
