//! The tracker's core: plays a requested clip into joint targets at 50 Hz with one of two
//! backends, and reports progress. Resident (§4.2): while nothing plays, or while the arbiter does
//! not forward it, it tracks the standing pose, so its history is warm and a switch needs no
//! warm-up. No I/O.

use std::collections::VecDeque;

use abot_msgs::abot_msgs::msg::{BehaviorState, JointTargets, LowState, MotionReference, TrackingStatus};
use abot_msgs::std_msgs::msg::Header;
use abot_msgs::time::to_ros_time;
use abot_msgs::time::Nanos;
use abot_robot::RobotModel;
use nalgebra::{Isometry3, Quaternion, UnitQuaternion, Vector3};

use crate::flow::FlowPolicy;
use crate::library::Library;
use crate::observation::{observation, window_frame, TrackingInputs, HISTORY, PROPRIO_DIM};
use crate::Clip;

/// The name the arbiter gives this runner in `BehaviorState.active_runner`.
pub const RUNNER_NAME: &str = "tracking";

/// A reference foot this close to the ground carries weight (gravity feedforward), m.
const CONTACT_HEIGHT: f64 = 0.01;

pub enum Backend {
    /// PD on the reference joint angles with gravity feedforward: the non-learned baseline.
    Reference { kp: f64, kd: f64 },
    /// The flow-matching policy (ONNX).
    Flow(Box<FlowState>),
}

pub struct FlowState {
    pub policy: FlowPolicy,
    /// Past 45-d proprioceptive blocks, oldest first.
    history: VecDeque<Vec<f32>>,
    /// The previous a_total, policy order.
    last_action: Vec<f64>,
    /// What the last tick fed the networks.
    last_inputs: Option<FlowInputs>,
}

/// The flow policy's inputs of one tick, as the graphs take them (policy joint order).
#[derive(Debug, Clone, PartialEq)]
pub struct FlowInputs {
    /// The normalized lookahead window (20 × 24).
    pub window: Vec<f32>,
    /// The 10 past 45-d proprioceptive blocks, oldest first.
    pub history: Vec<f32>,
    /// The current 45-d block and the 24-d reference command.
    pub proprio: Vec<f32>,
    pub reference: Vec<f32>,
}

impl FlowState {
    pub fn new(policy: FlowPolicy) -> Self {
        let n = policy.contract.joint_names.len();
        FlowState { policy, history: VecDeque::with_capacity(HISTORY), last_action: vec![0.0; n], last_inputs: None }
    }
}

struct Playing {
    clip: Clip,
    start: Nanos,
    /// Heading of the robot when the clip started: the reference is turned to it.
    yaw: f64,
}

pub struct TrackerCore {
    model: RobotModel,
    library: Library,
    backend: Backend,
    /// The standing pose as a one-frame clip, tracked while idle.
    idle: Clip,
    playing: Option<Playing>,
    done: bool,
    active: bool,
    latest: Option<LowState>,
    latest_received: Nanos,
    pub state_stale_after: Nanos,
    rate_hz: f64,
    status: TrackingStatus,
    pub requests_rejected: u64,
    pub last_error: String,
}

fn orientation_of(state: &LowState) -> UnitQuaternion<f64> {
    let o = &state.imu_orientation;
    UnitQuaternion::from_quaternion(Quaternion::new(o.w, o.x, o.y, o.z))
}

impl TrackerCore {
    /// The tick rate, Hz.
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    pub fn new(model: RobotModel, library: Library, backend: Backend, rate_hz: f64) -> Self {
        let q0 = model.nominal_pose();
        let idle = Clip {
            name: String::new(),
            text: "standing".into(),
            tags: Vec::new(),
            looping: false,
            frame_duration: 1.0 / rate_hz,
            frames: vec![crate::Frame { root: Isometry3::identity(), q: q0.clone() }; 2],
        };
        TrackerCore {
            model,
            library,
            backend,
            idle,
            playing: None,
            done: false,
            active: false,
            latest: None,
            latest_received: Nanos::MIN / 2,
            state_stale_after: 100_000_000,
            rate_hz,
            status: TrackingStatus::default(),
            requests_rejected: 0,
            last_error: String::new(),
        }
    }

    pub fn library(&self) -> &Library {
        &self.library
    }

    pub fn on_lowstate(&mut self, state: LowState, now: Nanos) {
        let o = &state.imu_orientation;
        let finite = state.motor_state.iter().all(|m| m.q.is_finite() && m.dq.is_finite())
            && [o.w, o.x, o.y, o.z].iter().all(|v| v.is_finite());
        if finite {
            self.latest = Some(state);
            self.latest_received = now;
        }
    }

    pub fn on_behavior_state(&mut self, state: &BehaviorState) {
        let active = state.active_runner == RUNNER_NAME;
        if self.active && !active {
            // Handed back (clip done or interrupted): stop playing, track standing again.
            self.playing = None;
            self.done = false;
        }
        self.active = active;
    }

    /// A request: a library clip by name (no frames), or a whole reference (from ik_reference),
    /// validated like a library clip. Starts at `now`.
    pub fn on_request(&mut self, request: MotionReference, now: Nanos) -> Result<(), String> {
        let clip = if request.frames.is_empty() {
            self.library.clips.get(&request.name).cloned().ok_or_else(|| {
                format!("unknown clip `{}` (library: {})", request.name, self.library.names().join(", "))
            })
        } else {
            crate::library::from_reference(&request, &self.model)
        };
        match clip {
            Ok(clip) => {
                let yaw = self.latest.as_ref().map_or(0.0, |s| orientation_of(s).euler_angles().2);
                self.playing = Some(Playing { clip, start: now, yaw });
                self.done = false;
                Ok(())
            }
            Err(e) => {
                self.requests_rejected += 1;
                self.last_error = e.clone();
                Err(e)
            }
        }
    }

    pub fn status(&self) -> &TrackingStatus {
        &self.status
    }

    /// One tick at `now`: targets (None without fresh robot state or when the backend fails).
    pub fn step(&mut self, now: Nanos) -> Option<JointTargets> {
        if now - self.latest_received > self.state_stale_after {
            return None;
        }
        let state = self.latest.clone()?;
        let (clip, t, yaw) = match &self.playing {
            Some(p) => (&p.clip, (now - p.start) as f64 / 1e9, p.yaw),
            None => (&self.idle, 0.0, orientation_of(&state).euler_angles().2),
        };
        let frame = clip.sample(t);
        let reference_dq = clip.velocity(t);
        let finished = self.playing.is_some() && !clip.looping && t >= clip.duration();
        let heading = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        let reference_orientation = heading * frame.root.rotation;
        let measured: Vec<f64> = state.motor_state.iter().map(|m| m.q).collect();
        let n = self.model.num_joints();
        // Each backend computes only what it uses: grounded feet for the feedforward, the
        // lookahead window for the policy.
        let command = match &mut self.backend {
            Backend::Reference { kp, kd } => {
                let stance = reference_stance(&self.model, &frame);
                let tau = self
                    .model
                    .gravity_compensation(&measured, &orientation_of(&state), stance)
                    .map(|(tau, _)| tau)
                    .unwrap_or_else(|_| vec![0.0; n]);
                Ok((frame.q.clone(), reference_dq.clone(), vec![*kp; n], vec![*kd; n], tau))
            }
            Backend::Flow(flow) => {
                let lookahead: Vec<(Vec<f64>, Vec<f64>)> = (0..crate::observation::LOOKAHEAD)
                    .map(|k| {
                        let tk = t + k as f64 / self.rate_hz;
                        (clip.sample(tk).q, clip.velocity(tk))
                    })
                    .collect();
                flow_targets(flow, &state, &frame.q, &reference_dq, reference_orientation, &lookahead)
            }
        };
        let (q, dq, kp, kd, tau_ff) = match command {
            Ok(c) => c,
            Err(e) => {
                self.last_error = e;
                return None;
            }
        };
        let rms = (frame.q.iter().zip(&measured).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / n as f64).sqrt();
        let frame_index = ((t / clip.frame_duration).round() as usize).min(clip.frames.len() - 1);
        if finished {
            self.done = true;
        }
        let header = Header { stamp: to_ros_time(now), frame_id: String::new() };
        self.status = TrackingStatus {
            header: header.clone(),
            motion: clip.name.clone(),
            active: self.active,
            done: self.done,
            frame: frame_index as u32,
            num_frames: clip.frames.len() as u32,
            progress: if clip.duration() > 0.0 { (t / clip.duration()).clamp(0.0, 1.0) } else { 1.0 },
            joint_error_rad: rms,
            inputs: Vec::new(), // the shell's subscriptions
        };
        Some(JointTargets {
            header,
            input_stamp: state.header.stamp.clone(),
            source: format!("{RUNNER_NAME}/{}", self.backend_name()),
            joint_names: self.model.joint_names().to_vec(),
            q,
            dq,
            kp,
            kd,
            tau_ff,
        })
    }

    /// What the flow backend's last tick fed its networks (None for the reference backend or
    /// before the first tick): the student's observation for training.
    pub fn flow_inputs(&self) -> Option<&FlowInputs> {
        match &self.backend {
            Backend::Flow(flow) => flow.last_inputs.as_ref(),
            Backend::Reference { .. } => None,
        }
    }

    pub fn backend_name(&self) -> &'static str {
        match self.backend {
            Backend::Reference { .. } => "reference",
            Backend::Flow(_) => "flow",
        }
    }
}

/// Feet of the reference frame on the ground (model leg order).
fn reference_stance(model: &RobotModel, frame: &crate::Frame) -> [bool; 4] {
    let feet = crate::library::feet_in_world(model, frame);
    std::array::from_fn(|leg| feet[leg].z < model.legs()[leg].foot_radius + CONTACT_HEIGHT)
}

type Command = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

/// The flow backend's targets: build the observation (policy order), run the tick, q* = q0 + α·a.
fn flow_targets(
    flow: &mut FlowState,
    state: &LowState,
    reference_q: &[f64],
    reference_dq: &[f64],
    reference_orientation: UnitQuaternion<f64>,
    lookahead: &[(Vec<f64>, Vec<f64>)],
) -> Result<Command, String> {
    let map = flow.policy.mapping.clone();
    let c = flow.policy.contract.clone();
    let spec = flow.policy.spec.clone();
    let q: Vec<f64> = state.motor_state.iter().map(|m| m.q).collect();
    let dq: Vec<f64> = state.motor_state.iter().map(|m| m.dq).collect();
    let w = &state.imu_angular_velocity;
    let (q, dq) = (map.urdf_to_policy(&q), map.urdf_to_policy(&dq));
    let (rq, rdq) = (map.urdf_to_policy(reference_q), map.urdf_to_policy(reference_dq));
    let o = observation(&TrackingInputs {
        q: &q,
        dq: &dq,
        default_pose: &c.default_pose,
        angular_velocity: Vector3::new(w.x, w.y, w.z),
        orientation: orientation_of(state),
        reference_orientation,
        last_action: &flow.last_action,
        reference_q: &rq,
        reference_dq: &rdq,
    });
    let as_f32 = |v: &[f64]| v.iter().map(|x| *x as f32).collect::<Vec<f32>>();
    let proprio = as_f32(&o[..PROPRIO_DIM]);
    let reference = as_f32(&o[PROPRIO_DIM..]);
    if flow.history.is_empty() {
        flow.history.extend(std::iter::repeat_n(proprio.clone(), HISTORY));
    }
    let history: Vec<f32> = flow.history.iter().flatten().copied().collect();
    let window: Vec<f32> = lookahead
        .iter()
        .flat_map(|(q, dq)| {
            window_frame(
                &map.urdf_to_policy(q),
                &map.urdf_to_policy(dq),
                &c.default_pose,
                &spec.window_mean,
                &spec.window_std,
            )
        })
        .map(|x| x as f32)
        .collect();
    let noise = flow.policy.noise();
    let tick = flow.policy.tick(&window, &history, &proprio, &reference, &noise)?;
    flow.history.pop_front();
    flow.history.push_back(proprio.clone());
    flow.last_inputs = Some(FlowInputs { window, history, proprio, reference });
    flow.last_action = tick.a_total.clone();
    let targets = abot_policy::action_to_targets(
        &c.default_pose,
        c.action_scale,
        &tick.a_total.iter().map(|x| *x as f32).collect::<Vec<_>>(),
    );
    let n = targets.len();
    Ok((map.policy_to_urdf(&targets), vec![0.0; n], map.policy_to_urdf(&c.kp), map.policy_to_urdf(&c.kd), vec![0.0; n]))
}
