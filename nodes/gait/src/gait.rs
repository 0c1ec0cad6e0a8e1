//! The `gait` backend: an omnidirectional trot that needs no learned weights (docs/ARCHITECTURE.md: a
//! heuristic trot with gravity feedforward on the stance legs and an integral velocity term walks a
//! Go2-sized robot at 0.3–0.8 m/s).
//!
//! Feet are planned in the base frame, so the stance legs hold the body parallel to the ground,
//! with extra roll/pitch feedback from the IMU. Diagonal pairs (FL+RR, FR+RL) alternate. A stance foot moves backwards under the body at the
//! commanded velocity; a swing foot flies on a min-jerk path to a Raibert foothold placed ahead by
//! half a stance of travel and corrected by the velocity error. Leg IK turns foot targets into
//! joint targets; the stance legs carry the weight through gravity feedforward. With a zero command
//! the trot steps in place for one period and then stands on all four feet.
//!
//! With a fresh height map (`/lidar/height_map`, [`TerrainView`]) the trot steps on the terrain
//! (issue 14): each foot remembers the ground height it landed on; the body keeps its height above
//! the mean of its feet's ground and pitches to the line from the rear feet's ground to the front
//! feet's (stairs, slopes); a foothold on an edge, a riser or over a gap moves to the nearest safe
//! spot within `foothold_search_m`; a swing clears the highest ground its path crosses by
//! `swing_height`; and the speed is capped where the ground ahead is rough. Without one (never
//! had, or stale) it is the blind trot above on the ground it last knew, slowed to `blind_speed`
//! once a map was lost while walking.

use abot_estimator::BaseEstimate;
use abot_robot::{min_jerk, RobotModel};

use crate::terrain::{TerrainView, EDGE_STEP_M};
use nalgebra::{Matrix3, UnitQuaternion, Vector2, Vector3};

/// Below this planar speed (m/s) a caught robot's stance pair is the lower one, not the one ahead.
pub const CATCH_BY_HEIGHT_BELOW: f64 = 0.1;

/// Gait parameters (launch-config parameters).
#[derive(Debug, Clone)]
pub struct GaitConfig {
    /// One full trot cycle, s.
    pub period_s: f64,
    /// Fraction of the cycle a foot is on the ground.
    pub duty: f64,
    /// Apex of a swing foot above the ground, m, and what it adds up a step (the swing leg lags
    /// its plan, and the rear feet met the riser's edge with the plain apex).
    pub swing_height: f64,
    pub step_up_clearance: f64,
    pub stance_kp: f64,
    pub stance_kd: f64,
    pub swing_kp: f64,
    pub swing_kd: f64,
    /// Raibert foothold correction, m per (m/s) of velocity error.
    pub raibert_gain: f64,
    /// Proportional term on the velocity error (the stance feet push the body towards the
    /// command: it damps the sway after a stop), and its bound (m/s; rad/s for yaw).
    pub velocity_gain: f64,
    pub velocity_correction_limit: f64,
    /// Integral term on the velocity error, 1/s, and its bound (m/s; rad/s for yaw).
    pub integral_gain: f64,
    pub integral_limit: f64,
    /// Commands below this (m/s, rad/s) count as "stand still".
    pub standstill_threshold: f64,
    /// Largest horizontal distance of a foothold from the foot's nominal position, m.
    pub max_step: f64,
    /// Roll/pitch feedback on the foot targets (0: none, 1: as much again as the legs' own).
    pub attitude_gain: f64,
    /// The executed command follows the requested one at most this fast, speeding up and slowing
    /// down: m/s² (planar), rad/s² (yaw). Set from the robot profile's command envelope.
    pub max_acceleration: f64,
    pub max_deceleration: f64,
    pub max_yaw_acceleration: f64,
    pub max_yaw_deceleration: f64,
    /// The robot profile's command envelope: what the gait executes (the command plus its
    /// velocity feedback) stays inside it. Set by `with_envelope`.
    pub envelope: Option<abot_robot::profile::CommandEnvelope>,
    /// Perceptive stepping: how far a foothold may move off an edge, m; the speed cap where the
    /// ground ahead varies by more than `rough_above_m` (m/s); the cap after the height map was
    /// lost while walking (m/s); the body's pitch limit (rad) and how fast its height reference
    /// (m/s) and pitch (rad/s) follow the feet.
    pub foothold_search_m: f64,
    pub rough_above_m: f64,
    pub terrain_speed: f64,
    pub blind_speed: f64,
    pub max_pitch: f64,
    pub height_rate: f64,
    pub pitch_rate: f64,
}

impl Default for GaitConfig {
    fn default() -> Self {
        GaitConfig {
            period_s: 0.4,
            duty: 0.5,
            swing_height: 0.07,
            step_up_clearance: 0.04,
            stance_kp: 40.0,
            stance_kd: 2.0,
            swing_kp: 30.0,
            swing_kd: 0.8,
            raibert_gain: 0.15,
            velocity_gain: 1.0,
            velocity_correction_limit: 0.3,
            integral_gain: 1.0,
            integral_limit: 0.3,
            standstill_threshold: 0.05,
            max_step: 0.16,
            attitude_gain: 0.5,
            // The robot profile's command envelope holds these (`with_envelope`); until it is
            // applied they are unset, and `validate` refuses the config.
            max_acceleration: f64::NAN,
            max_deceleration: f64::NAN,
            max_yaw_acceleration: f64::NAN,
            max_yaw_deceleration: f64::NAN,
            envelope: None,
            foothold_search_m: 0.12,
            rough_above_m: 0.05,
            terrain_speed: 0.25,
            blind_speed: 0.3,
            max_pitch: 0.5,
            height_rate: 0.3,
            pitch_rate: 0.6,
        }
    }
}

impl GaitConfig {
    /// The acceleration limits of the robot's command envelope.
    pub fn with_envelope(self, e: &abot_robot::profile::CommandEnvelope) -> Self {
        GaitConfig {
            max_acceleration: e.max_acceleration,
            max_deceleration: e.max_deceleration,
            max_yaw_acceleration: e.max_yaw_acceleration,
            max_yaw_deceleration: e.max_yaw_deceleration,
            envelope: Some(e.clone()),
            ..self
        }
    }

    /// Every parameter must make sense before the gait may drive motors.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("period_s", self.period_s),
            ("swing_height", self.swing_height),
            ("stance_kp", self.stance_kp),
            ("swing_kp", self.swing_kp),
            ("max_step", self.max_step),
            ("max_acceleration", self.max_acceleration),
            ("max_deceleration", self.max_deceleration),
            ("max_yaw_acceleration", self.max_yaw_acceleration),
            ("max_yaw_deceleration", self.max_yaw_deceleration),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                let hint = if name.contains("celeration") {
                    " (from the robot profile: GaitConfig::with_envelope)"
                } else {
                    ""
                };
                return Err(format!("gait.{name} must be > 0, got {value}{hint}"));
            }
        }
        if self.envelope.is_none() {
            return Err("gait.envelope is unset (from the robot profile: GaitConfig::with_envelope)".into());
        }
        if !(self.step_up_clearance.is_finite() && self.step_up_clearance >= 0.0) {
            return Err(format!("gait.step_up_clearance must be >= 0, got {}", self.step_up_clearance));
        }
        // Below 0.5 both diagonal pairs would be in the air at once.
        if !(self.duty >= 0.5 && self.duty < 0.8) {
            return Err(format!("gait.duty must be in [0.5, 0.8), got {}", self.duty));
        }
        Ok(())
    }
}

/// Whether the gait is stepping.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GaitMode {
    Standing,
    Trotting,
}

impl GaitMode {
    pub fn name(self) -> &'static str {
        match self {
            GaitMode::Standing => "standing",
            GaitMode::Trotting => "trotting",
        }
    }
}

/// What one tick of the gait sees.
#[derive(Debug, Clone)]
pub struct GaitInput<'a> {
    /// Measured joint positions, URDF order.
    pub q: &'a [f64],
    pub estimate: &'a BaseEstimate,
    /// (v_x, v_y, yaw rate) in the base frame.
    pub command: Vector3<f64>,
    /// Not forwarded by the arbiter: once slowed down, stop at the next touchdown instead of
    /// stepping in place first.
    pub settle: bool,
    pub dt: f64,
    /// The terrain, when a fresh height map is there.
    pub terrain: Option<&'a TerrainView<'a>>,
}

/// How the gait sees the ground.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TerrainMode {
    /// No height map yet: flat ground assumed.
    Blind,
    /// Stepping on the height map.
    Perceptive,
    /// The height map went stale while walking: blind, slowed down.
    Lost,
}

impl TerrainMode {
    pub fn name(self) -> &'static str {
        match self {
            TerrainMode::Blind => "blind",
            TerrainMode::Perceptive => "perceptive",
            TerrainMode::Lost => "blind: height map lost",
        }
    }
}

/// Joint-space targets, URDF order (the robot crate's type, the one the arbiter and bridge check).
pub use abot_robot::JointCommand;

/// The trot's planner state.
#[derive(Debug, Clone)]
pub struct TrotGait {
    model: RobotModel,
    config: GaitConfig,
    /// Nominal foot positions in the base frame (standing pose), model leg order.
    nominal: [Vector3<f64>; 4],
    /// Base height above the foot centres when standing.
    height: f64,
    /// Phase offset of each leg in the cycle: diagonal pairs half a cycle apart.
    offsets: [f64; 4],
    mode: GaitMode,
    phase: f64,
    /// The planned position of each foot in the base frame, and where it lifted off.
    feet: [Vector3<f64>; 4],
    liftoff: [Vector3<f64>; 4],
    in_swing: [bool; 4],
    /// Integral of the velocity error (v_x, v_y, yaw rate).
    integral: Vector3<f64>,
    /// The requested command after the acceleration limits.
    smoothed: Vector3<f64>,
    /// Time the command has been ~0 while trotting, s.
    quiet_for: f64,
    /// The last joint targets, held for a leg whose foot target is out of reach.
    last_q: Vec<f64>,
    pub ik_failures: u64,
    /// The ground height (odometry z) under each foot where it stands or will land, whether it
    /// was seen, the body's height reference (their mean, rate-limited) and its pitch, rad (nose
    /// up positive).
    ground: [f64; 4],
    ground_seen: [bool; 4],
    reference: f64,
    pitch: f64,
    terrain_mode: TerrainMode,
    /// Footholds moved off an edge, riser or gap (at touchdown), and whether each foot's was.
    pub footholds_moved: u64,
    moved: [bool; 4],
    /// Perceptive stepping: where each swinging foot will land, odometry (x, y), and the ground
    /// height there (None: not picked yet, or blind).
    committed: [Option<(f64, f64, f64)>; 4],
}

/// Up a step, the parts of the swing (fractions) in which the foot rises to its apex, crosses
/// to the foothold, and sets down.
const STEP_UP_RISE: (f64, f64) = (0.0, 0.35);
const STEP_UP_CROSS: (f64, f64) = (0.25, 0.7);
const STEP_UP_SET_DOWN: (f64, f64) = (0.7, 1.0);

/// min_jerk over the part [a, b] of the swing (0 before it, 1 after), and its rate in s.
fn span(s: f64, (a, b): (f64, f64)) -> (f64, f64) {
    let (m, dm) = min_jerk(((s - a) / (b - a)).clamp(0.0, 1.0));
    (m, if s > a && s < b { dm / (b - a) } else { 0.0 })
}

/// Swing apex profile: 64 s³(1−s)³ peaks at 1 at s = ½ with zero slope at both ends, and its
/// derivative.
fn swing_bump(s: f64) -> (f64, f64) {
    let s = s.clamp(0.0, 1.0);
    let u = 1.0 - s;
    (64.0 * s.powi(3) * u.powi(3), 192.0 * s * s * u * u * (u - s))
}

impl TrotGait {
    pub fn new(model: RobotModel, config: GaitConfig) -> Result<Self, String> {
        config.validate()?;
        let q0 = model.nominal_pose();
        let mut nominal = [Vector3::zeros(); 4];
        for (leg, foot) in nominal.iter_mut().enumerate() {
            *foot = model.foot_position(&q0, leg).map_err(|e| e.to_string())?;
        }
        let height = -nominal.iter().map(|p| p.z).sum::<f64>() / 4.0;
        // Diagonal pairs by name, so a model with another leg order still trots diagonally.
        let offsets = std::array::from_fn(|leg| match model.legs()[leg].name {
            "FL" | "RR" => 0.0,
            _ => 0.5,
        });
        Ok(TrotGait {
            config,
            nominal,
            height,
            offsets,
            mode: GaitMode::Standing,
            phase: 0.0,
            feet: nominal,
            liftoff: nominal,
            in_swing: [false; 4],
            integral: Vector3::zeros(),
            smoothed: Vector3::zeros(),
            quiet_for: 0.0,
            last_q: q0,
            ik_failures: 0,
            ground: [0.0; 4],
            ground_seen: [false; 4],
            reference: 0.0,
            pitch: 0.0,
            terrain_mode: TerrainMode::Blind,
            footholds_moved: 0,
            moved: [false; 4],
            committed: [None; 4],
            model,
        })
    }

    pub fn terrain_mode(&self) -> TerrainMode {
        self.terrain_mode
    }

    /// The body's pitch set point from the terrain, rad (nose up positive).
    pub fn body_pitch(&self) -> f64 {
        self.pitch
    }

    /// The plan height of a foot on ground `g`: the body `height` above the feet's mean ground.
    fn foot_z(&self, g: f64) -> f64 {
        -self.height + (g - self.reference)
    }

    /// Feet the terrain has not placed yet take the ground under them; the height reference and
    /// pitch follow the feet's ground (swing feet count with where they land).
    fn follow_terrain(&mut self, terrain: Option<&TerrainView>, stance_feet: &[Option<Vector3<f64>>; 4], dt: f64) {
        if let Some(t) = terrain {
            // A planted foot's ground is where the leg measures it (kinematics, levelled): the
            // map's heights drift with the odometry's height, a leg's do not.
            for (leg, foot) in stance_feet.iter().enumerate() {
                if let (Some(p), true) = (foot, self.ground_seen[leg]) {
                    self.ground[leg] = t.base_height() + p.z;
                }
            }
            let first = !self.ground_seen.iter().any(|&s| s);
            for leg in 0..4 {
                if !self.ground_seen[leg] && !self.in_swing[leg] {
                    if let Some(h) = t.height(self.feet[leg].x, self.feet[leg].y) {
                        self.ground[leg] = h + self.model.legs()[leg].foot_radius;
                        self.ground_seen[leg] = true;
                    }
                }
            }
            let seen: Vec<f64> = (0..4).filter(|&l| self.ground_seen[l]).map(|l| self.ground[l]).collect();
            if seen.is_empty() {
                return;
            }
            // A foot the map does not see yet (under the body, at first) stands where the seen
            // ones do; at first sight the reference jumps with them (the plan does not move).
            let mean_seen = seen.iter().sum::<f64>() / seen.len() as f64;
            for leg in 0..4 {
                if !self.ground_seen[leg] {
                    self.ground[leg] = mean_seen;
                }
            }
            if first {
                self.reference = self.ground.iter().sum::<f64>() / 4.0;
            }
        }
        let c = &self.config;
        let mean = self.ground.iter().sum::<f64>() / 4.0;
        let step = c.height_rate * dt;
        self.reference += (mean - self.reference).clamp(-step, step);
        let (mut front, mut rear) = ((0.0, 0.0, 0), (0.0, 0.0, 0));
        for (leg, info) in self.model.legs().iter().enumerate() {
            let side = if info.name.starts_with('F') { &mut front } else { &mut rear };
            *side = (side.0 + self.ground[leg], side.1 + self.nominal[leg].x, side.2 + 1);
        }
        let n = |s: (f64, f64, i32)| (s.0 / s.2.max(1) as f64, s.1 / s.2.max(1) as f64);
        let ((gf, xf), (gr, xr)) = (n(front), n(rear));
        let want = ((gf - gr) / (xf - xr).max(0.1)).atan().clamp(-c.max_pitch, c.max_pitch);
        let turn = c.pitch_rate * dt;
        self.pitch += (want - self.pitch).clamp(-turn, turn);
    }

    pub fn mode(&self) -> GaitMode {
        self.mode
    }

    /// The arbiter hands the robot over on its nominal stance (it enters the runner only from
    /// `stand`, near the nominal pose): plan from that footprint, standing, with no history of the
    /// last walk. A settle stops the trot at the first touchdown with the other pair wherever its
    /// stance had carried it, and that footprint was kept: the next walk blended the standing
    /// robot into it and tipped it over (`abot soak`).
    pub fn take_over(&mut self) {
        self.mode = GaitMode::Standing;
        self.phase = 0.0;
        self.feet = self.nominal;
        self.liftoff = self.nominal;
        self.in_swing = [false; 4];
        self.integral = Vector3::zeros();
        self.smoothed = Vector3::zeros();
        self.quiet_for = 0.0;
        self.last_q = self.model.nominal_pose();
        self.ground_seen = [false; 4];
        self.ground = [self.reference; 4];
    }

    /// Takes a robot over mid-stride, its feet wherever they are (the arbiter's brake: the runner
    /// went quiet under a walking robot). The plan starts from the measured footprint and the
    /// executed velocity at the measured one, so that a zero command slows the robot down at the
    /// deceleration limit from the speed it has (a stand pose held at once cannot take a trot's
    /// momentum: 6 falls in 6 at 0.8 m/s). The diagonal pair further ahead of its nominal spot, in
    /// the direction of travel, carries the body (a swing nearly done lands early), and the pair
    /// behind swings now: the other way round, a pair trailing at the end of its stance had to
    /// carry the body for another half-cycle and the robot fell (2 of 13). Below
    /// `CATCH_BY_HEIGHT_BELOW` m/s, the lower pair stands. Blind: the ground is taken as flat.
    pub fn catch(&mut self, q: &[f64], estimate: &BaseEstimate) -> Result<(), String> {
        let level = abot_robot::level(&estimate.orientation);
        let to_plan = self.to_base(&level).inverse();
        let v = estimate.linear_velocity_body.xy();
        let ahead = v.try_normalize(1e-9).filter(|_| v.norm() >= CATCH_BY_HEIGHT_BELOW);
        let mut feet = [Vector3::zeros(); 4];
        // Per pair (FL+RR, FR+RL): how far its feet stand ahead (or, slow, how high they are).
        let mut score = [0.0, 0.0];
        for (leg, foot) in feet.iter_mut().enumerate() {
            let measured = self.model.foot_position(q, leg).map_err(|e| e.to_string())?;
            *foot = to_plan * measured;
            score[usize::from(self.offsets[leg] != 0.0)] += match ahead {
                Some(direction) => (foot.xy() - self.nominal[leg].xy()).dot(&direction),
                None => -(level * measured).z,
            };
        }
        // The pair with the lower score swings now: phase 0 lifts the FL+RR pair, ½ the other.
        self.phase = if score[0] < score[1] { 0.0 } else { 0.5 };
        let measured = Vector3::new(v.x, v.y, estimate.angular_velocity.z);
        let measured = self.config.envelope.as_ref().map_or(measured, |e| e.project(&measured).0);
        self.mode = GaitMode::Trotting;
        self.feet = feet;
        self.liftoff = feet;
        self.in_swing = [false; 4];
        self.integral = Vector3::zeros();
        self.smoothed = measured;
        self.quiet_for = 0.0;
        self.last_q = q.to_vec();
        self.ground_seen = [false; 4];
        self.ground = [self.reference; 4];
        self.terrain_mode = TerrainMode::Blind;
        Ok(())
    }

    /// Stance per leg as planned (model leg order).
    pub fn stance(&self) -> [bool; 4] {
        self.in_swing.map(|s| !s)
    }

    pub fn phase(&self) -> f64 {
        self.phase
    }

    /// The integral velocity term (v_x, v_y, yaw rate) the trot adds to its command.
    pub fn integral(&self) -> Vector3<f64> {
        self.integral
    }

    fn swing_fraction(&self) -> f64 {
        1.0 - self.config.duty
    }

    /// One control tick.
    pub fn step(&mut self, input: &GaitInput) -> JointCommand {
        let c = self.config.clone();
        let dt = input.dt.clamp(0.0, 0.1);
        let terrain = input.terrain;
        self.terrain_mode = match (terrain, self.terrain_mode) {
            (Some(_), _) => TerrainMode::Perceptive,
            (None, TerrainMode::Perceptive) if self.mode == GaitMode::Trotting => TerrainMode::Lost,
            (None, TerrainMode::Lost) => TerrainMode::Lost,
            (None, _) => TerrainMode::Blind,
        };
        // Slower where the ground ahead is rough, and once blind after seeing it.
        let cap = match (terrain, self.terrain_mode) {
            (Some(t), _) if t.roughness_ahead(0.8, 0.3) > c.rough_above_m => c.terrain_speed,
            (None, TerrainMode::Lost) => c.blind_speed,
            _ => f64::INFINITY,
        };
        let mut requested_command = input.command;
        let planar = requested_command.xy().norm();
        if planar > cap {
            let k = cap / planar;
            requested_command.x *= k;
            requested_command.y *= k;
        }
        let input = &GaitInput { command: requested_command, ..input.clone() };
        // Acceleration limits: a step in the request becomes a ramp (a sudden stop would leave
        // the body swinging over planted feet; a sudden start into a fast combined walk tipped it
        // over). Speeding up is gentler than slowing down.
        let speeding_up = |now: f64, want: f64| want * now >= 0.0 && want.abs() > now.abs();
        let mut step = Vector3::zeros();
        for k in 0..3 {
            let (up, down) = if k < 2 {
                (c.max_acceleration, c.max_deceleration)
            } else {
                (c.max_yaw_acceleration, c.max_yaw_deceleration)
            };
            step[k] = if speeding_up(self.smoothed[k], input.command[k]) { up } else { down } * dt;
        }
        let before = self.smoothed;
        self.smoothed += (input.command - self.smoothed).zip_map(&step, |d, s| d.clamp(-s, s));
        let command = self.smoothed;
        // A command that reverses makes the integral of the old direction's error stale: left
        // in, it drives the reversal on beyond the new command (a lateral and yaw reversal spun
        // the robot at 1.8 rad/s for a command of 0.76 and tipped it over: `abot soak`).
        for k in 0..3 {
            if before[k] * command[k] < 0.0 {
                self.integral[k] = 0.0;
            }
        }
        let is_moving = |v: &Vector3<f64>| v.xy().norm() > c.standstill_threshold || v.z.abs() > c.standstill_threshold;
        let requested = is_moving(&input.command);
        let moving = requested || is_moving(&command);
        let estimate = input.estimate;
        let measured =
            Vector3::new(estimate.linear_velocity_body.x, estimate.linear_velocity_body.y, estimate.angular_velocity.z);

        let previous_phase = self.phase;
        match self.mode {
            GaitMode::Standing if moving => {
                // Start with the FL+RR pair lifting off.
                self.mode = GaitMode::Trotting;
                self.phase = 0.0;
                self.quiet_for = 0.0;
            }
            GaitMode::Standing => {}
            GaitMode::Trotting => {
                self.quiet_for = if moving { 0.0 } else { self.quiet_for + dt };
                // On a 1e-9 grid: float drift must never put the two pairs in swing at once.
                let phase = ((self.phase + dt / c.period_s) * 1e9).round() / 1e9;
                self.phase = phase.rem_euclid(1.0);
            }
        }
        // Both pairs stepped in place for a full cycle (or at once when settling): stop when a
        // pair touches down.
        let touchdown = crossed(previous_phase, self.phase, self.swing_fraction())
            || crossed(previous_phase, self.phase, (self.swing_fraction() + 0.5).rem_euclid(1.0));
        let quiet_enough = if input.settle { !moving } else { self.quiet_for >= c.period_s };
        if self.mode == GaitMode::Trotting && quiet_enough && touchdown {
            self.mode = GaitMode::Standing;
            self.integral = Vector3::zeros();
            for leg in 0..4 {
                if self.in_swing[leg] {
                    self.feet[leg] = self.foothold(leg, &Vector3::zeros(), &Vector3::zeros(), terrain);
                    self.land(leg, terrain);
                }
            }
            self.in_swing = [false; 4];
        }
        // The stance feet as the legs measure them, in the level frame (perceptive stepping only).
        let mut stance_feet = [None; 4];
        if terrain.is_some() {
            let level = abot_robot::level(&input.estimate.orientation);
            for (leg, slot) in stance_feet.iter_mut().enumerate() {
                if !self.in_swing[leg] && input.estimate.contacts[leg] {
                    *slot = self.model.foot_position(input.q, leg).ok().map(|p| level * p);
                }
            }
        }
        self.follow_terrain(terrain, &stance_feet, dt);

        // The integral term only acts while asked to move: at a standstill it would creep.
        if self.mode == GaitMode::Trotting && requested {
            let error = command - measured;
            self.integral += error * c.integral_gain * dt;
            self.integral = self.integral.map(|v| v.clamp(-c.integral_limit, c.integral_limit));
        } else {
            self.integral = Vector3::zeros();
        }
        let correction = ((command - measured) * c.velocity_gain)
            .map(|v| v.clamp(-c.velocity_correction_limit, c.velocity_correction_limit));
        let velocity = match (self.mode, moving) {
            // The feedback may not take the executed velocity outside the envelope: during a
            // reversal the error is large by design, and command plus feedback reached 1.4 times
            // the yaw limit.
            (GaitMode::Trotting, _) => {
                let wanted = command + self.integral + correction;
                c.envelope.as_ref().map_or(wanted, |e| e.project(&wanted).0)
            }
            (GaitMode::Standing, _) => Vector3::zeros(),
        };
        if !moving {
            self.smoothed = Vector3::zeros();
        }

        let mut foot_velocity = [Vector3::zeros(); 4];
        if self.mode == GaitMode::Trotting {
            let swing_time = c.period_s * self.swing_fraction();
            for (leg, leg_velocity) in foot_velocity.iter_mut().enumerate() {
                let local = (self.phase + self.offsets[leg]).rem_euclid(1.0);
                let swing = local < self.swing_fraction();
                if swing && !self.in_swing[leg] {
                    self.liftoff[leg] = self.feet[leg];
                    self.committed[leg] = None;
                }
                if !swing && self.in_swing[leg] {
                    // Touchdown: the foot is where its swing was going.
                    self.feet[leg] = self.swing_target(leg, &velocity, &measured, terrain, 0.0).0;
                    self.committed[leg] = None;
                    self.land(leg, terrain);
                }
                self.in_swing[leg] = swing;
                if swing {
                    let s = local / self.swing_fraction();
                    let remaining = (1.0 - s) * swing_time;
                    let (target, now_at) = self.swing_target(leg, &velocity, &measured, terrain, remaining);
                    let start = self.liftoff[leg];
                    // Lift off where the foot stood, land on the ground of the foothold, and clear
                    // the ground in between (the foot swept along the way) by the swing height.
                    let radius = self.model.legs()[leg].foot_radius;
                    let landing = match (terrain, self.committed[leg]) {
                        (Some(_), Some((_, _, h))) => h + radius,
                        _ => self.reference,
                    };
                    let (z0, z1) = (start.z, self.foot_z(landing));
                    let top = terrain
                        .and_then(|t| t.clearance_along((start.x, start.y), now_at, radius))
                        .map_or(f64::NEG_INFINITY, |z| self.foot_z(z));
                    // The apex is the swing height over the highest of the ground it lifts off
                    // from, the landing and the ground between: a foot caught already lifted
                    // (`catch`) rises only the rest of the way.
                    let ground = self.foot_z(self.ground[leg]).max(z1).max(top);
                    let ((m, dm), (z, dz)) = if z1 > z0 + EDGE_STEP_M {
                        // Up a step: rise to the apex, cross at it, then set down (a box, not a
                        // bump). The swing leg lags its plan: with height and travel at once the
                        // feet met the riser's face below the tread (stairs, `terrain_probe`).
                        let apex = ground + c.swing_height + c.step_up_clearance;
                        let z = if s < STEP_UP_RISE.1 {
                            let (k, dk) = span(s, STEP_UP_RISE);
                            (z0 + (apex - z0) * k, (apex - z0) * dk)
                        } else if s < STEP_UP_SET_DOWN.0 {
                            (apex, 0.0)
                        } else {
                            let (k, dk) = span(s, STEP_UP_SET_DOWN);
                            (apex + (z1 - apex) * k, (z1 - apex) * dk)
                        };
                        (span(s, STEP_UP_CROSS), z)
                    } else {
                        // Down a step the foot keeps its height for the first half: it is over
                        // the edge at its new height. The bump clears what is higher still.
                        let (b, db) = swing_bump(s);
                        let (mz, dmz) = if z1 > z0 { span(s, (0.0, 0.5)) } else { span(s, (0.5, 1.0)) };
                        let lift = (c.swing_height + ground - z0.max(z1)).max(0.0);
                        (min_jerk(s), (z0 + (z1 - z0) * mz + lift * b, (z1 - z0) * dmz + lift * db))
                    };
                    let xy = start.xy() + (target.xy() - start.xy()) * m;
                    self.feet[leg] = Vector3::new(xy.x, xy.y, z);
                    let vxy = (target.xy() - start.xy()) * dm / swing_time;
                    *leg_velocity = Vector3::new(vxy.x, vxy.y, dz / swing_time);
                } else {
                    // On the ground the foot moves opposite to the body: −(v + ω × p). A foot due
                    // down but not yet there (a late swing, up a step) stays over its foothold: it
                    // moves with the body as measured, not as commanded, until it touches.
                    let p = self.feet[leg];
                    let late = terrain.is_some() && !input.estimate.contacts[leg];
                    let v = if late { &measured } else { &velocity };
                    let ground = -Vector2::new(v.x - v.z * p.y, v.y + v.z * p.x);
                    let xy = p.xy() + ground * dt;
                    self.feet[leg] = Vector3::new(xy.x, xy.y, self.foot_z(self.ground[leg]));
                    *leg_velocity = Vector3::new(ground.x, ground.y, 0.0);
                }
            }
        }
        if self.mode == GaitMode::Standing {
            // Standing: each foot on its own ground (the blind trot's flat footprint without a map).
            for leg in 0..4 {
                self.feet[leg].z = self.foot_z(self.ground[leg]);
            }
        }
        self.joint_command(input, &foot_velocity)
    }

    /// A foot lands: it stands on the ground of its foothold from now (what it was, where the
    /// map does not see it).
    fn land(&mut self, leg: usize, terrain: Option<&TerrainView>) {
        self.footholds_moved += u64::from(self.moved[leg]);
        match terrain.and_then(|t| t.height(self.feet[leg].x, self.feet[leg].y)) {
            Some(h) => {
                self.ground[leg] = h + self.model.legs()[leg].foot_radius;
                self.ground_seen[leg] = true;
            }
            None if terrain.is_none() => self.ground[leg] = self.reference,
            None => {}
        }
        self.feet[leg].z = self.foot_z(self.ground[leg]);
    }

    /// Where a swinging foot is going, in the plan frame at its touchdown `remaining` s from now,
    /// and the same spot in the plan frame now. With a height map the foothold is picked where the
    /// foot will land on the ground (the body moves on under the swing: the Raibert spot ahead by
    /// the rest of the swing's travel), moved off edges, and kept in the odometry frame: a later
    /// pick replaces it only when safe and on the same ground. A pick that changed sides of an
    /// edge mid-swing, from the tread below a riser to the one above, swung the foot into it.
    fn swing_target(
        &mut self,
        leg: usize,
        velocity: &Vector3<f64>,
        measured: &Vector3<f64>,
        terrain: Option<&TerrainView>,
        remaining: f64,
    ) -> (Vector3<f64>, (f64, f64)) {
        let p = self.raibert(leg, velocity, measured);
        let Some(t) = terrain else {
            self.moved[leg] = false;
            return (p, (p.x, p.y));
        };
        let travel = velocity.xy() * remaining;
        let ahead = (p.x + travel.x, p.y + travel.y);
        let safe = t.nearest_safe(ahead.0, ahead.1, self.config.foothold_search_m);
        let pick = safe.unwrap_or(ahead);
        let (ox, oy) = t.to_odom(pick.0, pick.1);
        let ground = t.height(pick.0, pick.1).unwrap_or(self.reference - self.model.legs()[leg].foot_radius);
        let same_ground = |(_, _, h): (f64, f64, f64)| (h - ground).abs() < EDGE_STEP_M;
        // No safe spot within reach: keep what was picked (a raw spot only while nothing was).
        if self.committed[leg].is_none_or(|c| safe.is_some() && same_ground(c)) {
            self.committed[leg] = Some((ox, oy, ground));
            self.moved[leg] = safe.is_some_and(|q| q != ahead);
        }
        let (cx, cy, _) = self.committed[leg].expect("picked above");
        let (x, y) = t.from_odom(cx, cy);
        (Vector3::new(x - travel.x, y - travel.y, p.z), (x, y))
    }

    /// Where a foot set down by a settle lands: the Raibert spot, moved off an edge (landing now,
    /// so with no travel to add and nothing to keep: `swing_target` is the walking swing's).
    fn foothold(
        &mut self,
        leg: usize,
        velocity: &Vector3<f64>,
        measured: &Vector3<f64>,
        terrain: Option<&TerrainView>,
    ) -> Vector3<f64> {
        let p = self.raibert(leg, velocity, measured);
        self.moved[leg] = false;
        let Some(t) = terrain else { return p };
        match t.nearest_safe(p.x, p.y, self.config.foothold_search_m) {
            Some((x, y)) if (x, y) != (p.x, p.y) => {
                self.moved[leg] = true;
                Vector3::new(x, y, p.z)
            }
            _ => p,
        }
    }

    /// The Raibert spot: the foot's nominal spot, moved ahead by half a stance of travel (linear
    /// and turning), plus the correction for the velocity error.
    fn raibert(&self, leg: usize, velocity: &Vector3<f64>, measured: &Vector3<f64>) -> Vector3<f64> {
        let c = &self.config;
        let p0 = self.nominal[leg];
        let half_stance = 0.5 * c.period_s * c.duty;
        let travel = Vector2::new(velocity.x - velocity.z * p0.y, velocity.y + velocity.z * p0.x) * half_stance;
        let correction = Vector2::new(measured.x - velocity.x, measured.y - velocity.y) * c.raibert_gain;
        let mut step = travel + correction;
        if step.norm() > c.max_step {
            step *= c.max_step / step.norm();
        }
        Vector3::new(p0.x + step.x, p0.y + step.y, -self.height)
    }

    /// base ← plan frame: the feet are planned in a frame the attitude feedback turns towards level;
    /// `measured` is level ← base, the IMU's roll and pitch (`abot_robot::level`).
    fn to_base(&self, measured: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
        let c = &self.config;
        if self.pitch == 0.0 {
            UnitQuaternion::identity().slerp(measured, c.attitude_gain)
        } else {
            let desired = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -self.pitch);
            UnitQuaternion::identity().slerp(&(desired.inverse() * measured), c.attitude_gain) * desired.inverse()
        }
    }

    fn joint_command(&mut self, input: &GaitInput, foot_velocity: &[Vector3<f64>; 4]) -> JointCommand {
        let c = &self.config;
        let n = self.model.num_joints();
        // Foot targets in the base frame make the stance legs' stiffness hold the body parallel
        // to the ground; `attitude_gain` adds feedback on the IMU's roll and pitch on top (a
        // nose-down body extends its front legs).
        // With a terrain pitch, the body's set point is pitched (level ← base, nose up for a
        // positive pitch): the feet are put in the pitched body's frame, and the feedback acts on
        // the error from it.
        let measured = abot_robot::level(&input.estimate.orientation);
        let to_base = self.to_base(&measured);
        // On the map a swing foot goes where it was picked: its target (the level heading frame)
        // is put in the base frame by the measured attitude, with no feedback on top (the
        // feedback would turn it by the tilt error and land it off the pick).
        let swing_to_base = input.terrain.map(|_| measured.inverse());
        let mut q = self.last_q.clone();
        let mut dq = vec![0.0; n];
        let (mut kp, mut kd) = (vec![c.stance_kp; n], vec![c.stance_kd; n]);
        let stance = self.stance();
        for (leg_index, leg) in self.model.legs().iter().enumerate() {
            let to_base = swing_to_base.filter(|_| !stance[leg_index]).unwrap_or(to_base);
            let target = to_base * self.feet[leg_index];
            match self.model.leg_ik(leg_index, &target) {
                Ok(angles) => {
                    for (k, &j) in leg.joints.iter().enumerate() {
                        q[j] = angles[k];
                    }
                }
                Err(_) => self.ik_failures += 1,
            }
            if let Ok(jacobian) = self.model.foot_jacobian(&q, leg_index) {
                // Damped least squares: near a straight knee a plain inverse would ask for huge
                // rates (and the D term would turn them into torque spikes).
                const DAMPING: f64 = 1e-3;
                let jjt = jacobian * jacobian.transpose() + Matrix3::identity() * DAMPING;
                let inverse = jjt.try_inverse().map(|m| jacobian.transpose() * m).unwrap_or_else(Matrix3::zeros);
                let joint_rates = inverse * (to_base * foot_velocity[leg_index]);
                for (k, &j) in leg.joints.iter().enumerate() {
                    let limit = self.model.limits(j).velocity;
                    dq[j] = joint_rates[k].clamp(-limit, limit);
                }
            }
            if !stance[leg_index] {
                for &j in &leg.joints {
                    kp[j] = c.swing_kp;
                    kd[j] = c.swing_kd;
                }
            }
        }
        self.last_q = q.clone();
        let tau_ff = match self.model.gravity_compensation(input.q, &input.estimate.orientation, stance) {
            Ok((tau, _)) => tau,
            Err(_) => vec![0.0; n],
        };
        JointCommand { q, dq, kp, kd, tau_ff }
    }
}

/// Whether the phase passed `mark` going from `from` to `to` (wrapping at 1).
fn crossed(from: f64, to: f64, mark: f64) -> bool {
    if to >= from {
        from < mark && mark <= to
    } else {
        mark > from || mark <= to
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::terrain::TerrainMemory;

    fn level_estimate(v: Vector3<f64>) -> BaseEstimate {
        BaseEstimate {
            orientation: UnitQuaternion::identity(),
            angular_velocity: Vector3::zeros(),
            linear_velocity_world: v,
            linear_velocity_body: v,
            position: Vector3::zeros(),
            contacts: [true; 4],
        }
    }

    /// The defaults with the acceleration limits of Tutu's profile (urdf/tutu.yaml).
    fn config() -> GaitConfig {
        let profile = concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/tutu.yaml");
        GaitConfig::default()
            .with_envelope(&abot_robot::profile::RobotProfile::from_file(profile).unwrap().command_envelope)
    }

    fn run(gait: &mut TrotGait, command: Vector3<f64>, seconds: f64) -> Vec<JointCommand> {
        let q0 = RobotModel::tutu().nominal_pose();
        let estimate = level_estimate(Vector3::new(command.x, command.y, 0.0));
        (0..(seconds / 0.02) as usize)
            .map(|_| {
                gait.step(&GaitInput { q: &q0, estimate: &estimate, command, settle: false, dt: 0.02, terrain: None })
            })
            .collect()
    }

    #[test]
    fn standing_still_holds_the_nominal_pose_with_the_weight_on_four_feet() {
        let model = RobotModel::tutu();
        let mut gait = TrotGait::new(model.clone(), config()).unwrap();
        let out = run(&mut gait, Vector3::zeros(), 1.0);
        let last = out.last().unwrap();
        for (a, b) in last.q.iter().zip(model.nominal_pose()) {
            assert!((a - b).abs() < 1e-9);
        }
        assert_eq!(gait.mode(), GaitMode::Standing);
        let (tau, _) =
            model.gravity_compensation(&model.nominal_pose(), &UnitQuaternion::identity(), [true; 4]).unwrap();
        assert_eq!(last.tau_ff, tau);
    }

    #[test]
    fn a_runner_taken_over_again_stands_on_the_nominal_footprint_not_where_a_settle_left_it() {
        let model = RobotModel::tutu();
        let nominal = model.nominal_pose();
        let mut gait = TrotGait::new(model, config()).unwrap();
        run(&mut gait, Vector3::new(0.6, 0.3, 0.7), 1.5);
        // The arbiter takes the robot to `stand`: the runner settles at its first touchdown, the
        // body still moving.
        let q0 = nominal.clone();
        let estimate = level_estimate(Vector3::new(0.6, 0.3, 0.0));
        let mut settled = None;
        for _ in 0..50 {
            let input = GaitInput {
                q: &q0,
                estimate: &estimate,
                command: Vector3::zeros(),
                settle: true,
                dt: 0.02,
                terrain: None,
            };
            settled = Some(gait.step(&input));
        }
        assert_eq!(gait.mode(), GaitMode::Standing);
        let off = |q: &[f64]| q.iter().zip(&nominal).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let left = off(&settled.unwrap().q);
        assert!(left > 0.1, "the settle stopped {left:.3} rad from the stand pose: nothing to test");
        gait.take_over();
        for out in run(&mut gait, Vector3::zeros(), 0.5) {
            assert!(off(&out.q) < 1e-9, "standing {:.3} rad from the stand pose", off(&out.q));
        }
        assert_eq!((gait.mode(), gait.phase()), (GaitMode::Standing, 0.0));
    }

    /// A walk at 0.8 m/s cut `walked_s` in, caught by a fresh gait: the walker's stance, the
    /// brake's, and the brake's first targets beside the joints it was caught at.
    fn catch_walk(walked_s: f64) -> ([bool; 4], TrotGait, JointCommand, Vec<f64>, BaseEstimate) {
        let model = RobotModel::tutu();
        let mut walker = TrotGait::new(model.clone(), config()).unwrap();
        let q = run(&mut walker, Vector3::new(0.8, 0.0, 0.0), walked_s).pop().unwrap().q;
        let mut brake = TrotGait::new(model, config()).unwrap();
        let estimate = level_estimate(Vector3::new(0.8, 0.0, 0.0));
        brake.catch(&q, &estimate).unwrap();
        let first = brake_step(&mut brake, &q, &estimate);
        (walker.stance(), brake, first, q, estimate)
    }

    fn brake_step(brake: &mut TrotGait, q: &[f64], estimate: &BaseEstimate) -> JointCommand {
        let input = GaitInput { q, estimate, command: Vector3::zeros(), settle: false, dt: 0.02, terrain: None };
        brake.step(&input)
    }

    #[test]
    fn a_robot_caught_early_in_a_swing_keeps_its_stance_pair_and_steps_to_a_stop_at_the_deceleration_limit() {
        // 1.05 s at a 0.4 s period: a quarter into the FR+RL swing, that pair behind the body.
        let (walking, mut brake, first, q, estimate) = catch_walk(1.05);
        assert_eq!(walking.iter().filter(|&&s| s).count(), 2, "mid-stride: {walking:?}");
        assert_eq!(brake.stance(), walking, "the pair carrying the body goes on carrying it");
        // The swinging legs start where they are.
        for (leg, info) in brake.model.legs().iter().enumerate().filter(|(leg, _)| !walking[*leg]) {
            for &j in &info.joints {
                assert!((first.q[j] - q[j]).abs() < 0.05, "leg {leg} joint {j}: {:.3} from {:.3}", first.q[j], q[j]);
            }
        }
        // Slowing down from 0.8 m/s takes 0.8 / max_deceleration; then one period in place.
        let c = config();
        let slowing = 0.8 / c.max_deceleration;
        let stood_at = (1..300)
            .find(|_| {
                brake_step(&mut brake, &q, &estimate);
                brake.mode() == GaitMode::Standing
            })
            .map(|tick| tick as f64 * 0.02)
            .expect("the brake never stood");
        assert!(
            stood_at >= slowing && stood_at <= slowing + 2.0 * c.period_s + 0.1,
            "stood {stood_at:.2} s after the catch (slowing down takes {slowing:.2} s)"
        );
    }

    #[test]
    fn a_robot_caught_late_in_a_swing_lands_the_swing_ahead_and_lifts_the_trailing_pair() {
        // Three quarters into the FR+RL swing: those feet are ahead, the stance pair's behind.
        let (walking, brake, ..) = catch_walk(1.15);
        assert_eq!(walking.iter().filter(|&&s| s).count(), 2, "mid-stride: {walking:?}");
        assert_eq!(brake.stance(), walking.map(|s| !s), "the pair ahead takes the body");
    }

    #[test]
    fn a_command_starts_a_diagonal_trot_with_two_feet_always_down() {
        let mut gait = TrotGait::new(RobotModel::tutu(), config()).unwrap();
        let legs: Vec<&str> = RobotModel::tutu().legs().iter().map(|l| l.name).collect();
        let mut swings = [0; 4];
        let q0 = RobotModel::tutu().nominal_pose();
        let estimate = level_estimate(Vector3::new(0.5, 0.0, 0.0));
        for _ in 0..100 {
            gait.step(&GaitInput {
                q: &q0,
                estimate: &estimate,
                command: Vector3::new(0.5, 0.0, 0.0),
                settle: false,
                dt: 0.02,
                terrain: None,
            });
            let stance = gait.stance();
            assert_eq!(stance.iter().filter(|s| **s).count(), 2, "{stance:?} at phase {}", gait.phase());
            let fl = legs.iter().position(|n| *n == "FL").unwrap();
            let rr = legs.iter().position(|n| *n == "RR").unwrap();
            assert_eq!(stance[fl], stance[rr], "FL and RR move together");
            for (leg, s) in stance.iter().enumerate() {
                swings[leg] += !s as usize;
            }
        }
        assert!(swings.iter().all(|&s| s > 30), "every leg swings: {swings:?}");
    }

    #[test]
    fn stance_feet_move_backwards_at_the_commanded_speed() {
        // Without the integral term: the fixed "measured" velocity here would wind it up while the
        // command ramps.
        let config = GaitConfig { integral_gain: 0.0, ..config() };
        let mut gait = TrotGait::new(RobotModel::tutu(), config).unwrap();
        let command = Vector3::new(0.5, 0.0, 0.0);
        run(&mut gait, command, 0.5);
        let stance_leg = gait.stance().iter().position(|s| *s).unwrap();
        let before = gait.feet[stance_leg];
        run(&mut gait, command, 0.04);
        let moved = gait.feet[stance_leg] - before;
        if gait.stance()[stance_leg] {
            assert!((moved.x + 0.5 * 0.04).abs() < 1e-9, "{moved:?}");
        }
    }

    #[test]
    fn a_zero_command_steps_in_place_then_stands_on_the_nominal_footprint() {
        let model = RobotModel::tutu();
        let mut gait = TrotGait::new(model.clone(), config()).unwrap();
        run(&mut gait, Vector3::new(0.6, 0.0, 0.3), 1.0);
        assert_eq!(gait.mode(), GaitMode::Trotting);
        let out = run(&mut gait, Vector3::zeros(), 1.2);
        assert_eq!(gait.mode(), GaitMode::Standing);
        for leg in 0..4 {
            assert!((gait.feet[leg] - gait.nominal[leg]).norm() < 0.02, "leg {leg}: {:?}", gait.feet[leg]);
        }
        assert!(out.last().unwrap().dq.iter().all(|v| *v == 0.0));
    }

    #[test]
    fn swing_feet_clear_the_ground_and_land_softly() {
        let mut gait = TrotGait::new(RobotModel::tutu(), config()).unwrap();
        let mut apex: f64 = 0.0;
        let q0 = RobotModel::tutu().nominal_pose();
        let estimate = level_estimate(Vector3::new(0.3, 0.0, 0.0));
        for _ in 0..200 {
            gait.step(&GaitInput {
                q: &q0,
                estimate: &estimate,
                command: Vector3::new(0.3, 0.0, 0.0),
                settle: false,
                dt: 0.005,
                terrain: None,
            });
            for leg in 0..4 {
                apex = apex.max(gait.feet[leg].z + gait.height);
            }
        }
        assert!((apex - 0.07).abs() < 0.005, "apex {apex}");
        assert_eq!(swing_bump(0.0), (0.0, 0.0));
        assert_eq!(swing_bump(1.0).0, 0.0);
    }

    /// Steps the gait `seconds` at `command` over `map` and returns each touchdown's foot in the
    /// odometry frame. The legs go where they are sent and the body where it is set: the measured
    /// joints are the last targets, the attitude and height the set points, and the body moves
    /// over the map at the executed velocity (level, heading +x).
    fn run_on(
        gait: &mut TrotGait,
        map: &TerrainMemory,
        command: Vector3<f64>,
        seconds: f64,
    ) -> Vec<(usize, Vector3<f64>)> {
        let mut q = RobotModel::tutu().nominal_pose();
        let mut estimate = level_estimate(Vector3::zeros());
        let mut landed = Vec::new();
        let dt = 0.02;
        for _ in 0..(seconds / dt) as usize {
            estimate.orientation = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -gait.body_pitch());
            estimate.position.z = if gait.ground_seen.iter().any(|&s| s) { gait.reference + gait.height } else { 0.33 };
            estimate.linear_velocity_body = Vector3::new(gait.smoothed.x, gait.smoothed.y, 0.0);
            estimate.linear_velocity_world = estimate.linear_velocity_body;
            let at = estimate.position;
            let view = TerrainView::new(map, &at, &UnitQuaternion::identity());
            let swinging = gait.in_swing;
            let touchdown: Vec<usize> = (0..4).filter(|&l| swinging[l] && gait.committed[l].is_some()).collect();
            let before = gait.committed;
            q = gait
                .step(&GaitInput { q: &q, estimate: &estimate, command, settle: false, dt, terrain: Some(&view) })
                .q;
            for leg in touchdown {
                if !gait.in_swing[leg] {
                    // Where it came down: the foothold it was going to (the stance has moved the
                    // plan's foot on since, with the body).
                    let (x, y, h) = gait.committed[leg].or(before[leg]).expect("a swing that picked its foothold");
                    landed.push((leg, Vector3::new(x, y, h)));
                }
            }
            estimate.position += Vector3::new(gait.smoothed.x, gait.smoothed.y, 0.0) * dt;
        }
        landed
    }

    #[test]
    fn on_a_step_the_front_feet_stand_higher_and_the_body_pitches_up() {
        // The front feet (x ~ 0.19) on a 0.1 m step that starts at x = 0, the rear ones below it.
        let map = crate::terrain::tests::memory_of(|x, _| if x >= 0.0 { 0.1 } else { 0.0 }, (0.0, 0.0));
        let mut gait = TrotGait::new(RobotModel::tutu(), config()).unwrap();
        run_on(&mut gait, &map, Vector3::zeros(), 1.0);
        assert_eq!(gait.terrain_mode(), TerrainMode::Perceptive);
        // The feet's ground as the legs measure it (the body lags its set points here, so not to
        // the millimetre): the front ones higher, and the body pitched nose up towards the slope.
        let legs = RobotModel::tutu().legs().iter().map(|l| l.name).collect::<Vec<_>>();
        let (front, rear): (Vec<usize>, Vec<usize>) = (0..4).partition(|&l| legs[l].starts_with('F'));
        let mean = |ls: &[usize]| ls.iter().map(|&l| gait.feet[l].z).sum::<f64>() / ls.len() as f64;
        let rise = mean(&front) - mean(&rear);
        assert!((0.05..=0.1).contains(&rise), "the front feet {rise} m above the rear ones in the plan");
        let slope = (0.1 / (gait.nominal[0].x - gait.nominal[2].x)).atan();
        assert!(
            gait.body_pitch() > 0.5 * slope && gait.body_pitch() <= slope + 1e-9,
            "pitch {} for a slope of {slope}",
            gait.body_pitch()
        );
        // On flat ground again the pitch goes back to level.
        let flat = crate::terrain::tests::memory_of(|_, _| 0.1, (0.0, 0.0));
        run_on(&mut gait, &flat, Vector3::new(0.3, 0.0, 0.0), 2.0);
        assert!(gait.body_pitch().abs() < 0.01, "{}", gait.body_pitch());
    }

    #[test]
    fn footholds_move_off_an_edge_and_swings_clear_a_step() {
        // A 0.15 m step 0.27 m ahead: the front feet's footholds at 0.5 m/s fall on its edge.
        let map = crate::terrain::tests::memory_of(|x, _| if x >= 0.27 { 0.15 } else { 0.0 }, (0.0, 0.0));
        let view = TerrainView::new(&map, &Vector3::new(0.0, 0.0, 0.33), &UnitQuaternion::identity());
        let mut gait = TrotGait::new(RobotModel::tutu(), config()).unwrap();
        let landed = run_on(&mut gait, &map, Vector3::new(0.5, 0.0, 0.0), 3.0);
        assert!(gait.footholds_moved > 0);
        assert!(landed.len() > 20);
        for (leg, p) in &landed {
            assert!(view.is_safe(p.x, p.y), "leg {leg} landed on an edge at {p:?}");
        }
        // A step at 0.22 m: the front feet land on it, and a swing over its edge clears it.
        let edge = 0.22;
        let map = crate::terrain::tests::memory_of(|x, _| if x >= edge { 0.15 } else { 0.0 }, (0.0, 0.0));
        let view = TerrainView::new(&map, &Vector3::new(0.0, 0.0, 0.33), &UnitQuaternion::identity());
        let mut gait = TrotGait::new(RobotModel::tutu(), config()).unwrap();
        let mut lowest_over_edge = f64::INFINITY;
        let q0 = RobotModel::tutu().nominal_pose();
        let command = Vector3::new(0.5, 0.0, 0.0);
        let estimate = BaseEstimate { position: Vector3::new(0.0, 0.0, 0.33), ..level_estimate(command) };
        for _ in 0..150 {
            gait.step(&GaitInput {
                q: &q0,
                estimate: &estimate,
                command,
                settle: false,
                dt: 0.02,
                terrain: Some(&view),
            });
            for leg in 0..4 {
                let crossing =
                    gait.liftoff[leg].x < edge - 0.04 && (edge - 0.02..edge + 0.02).contains(&gait.feet[leg].x);
                if gait.in_swing[leg] && crossing {
                    let d = gait.feet[leg].z - gait.foot_z(0.15);
                    lowest_over_edge = lowest_over_edge.min(d);
                }
            }
        }
        assert!(lowest_over_edge.is_finite(), "no swing crossed the edge");
        assert!(lowest_over_edge > 0.03, "a swing crossed the edge {lowest_over_edge} m above the step");
    }

    #[test]
    fn on_the_map_a_swing_foot_goes_where_it_was_planned_however_the_trunk_is_tilted() {
        // Flat seen ground, the trunk pitched 8 degrees nose down and rolled 3 (an attitude error:
        // the set point is level). The stance legs' targets carry the attitude feedback; a swing
        // foot's commanded angles put it, in the level frame, where the plan has it.
        let map = crate::terrain::tests::memory_of(|_, _| 0.0, (0.0, 0.0));
        let tilt = UnitQuaternion::from_euler_angles(0.05, 0.14, 0.0);
        let view = TerrainView::new(&map, &Vector3::new(0.0, 0.0, 0.33), &tilt);
        let model = RobotModel::tutu();
        let mut gait = TrotGait::new(model.clone(), config()).unwrap();
        let q0 = model.nominal_pose();
        let command = Vector3::new(0.5, 0.0, 0.0);
        let estimate =
            BaseEstimate { position: Vector3::new(0.0, 0.0, 0.33), orientation: tilt, ..level_estimate(command) };
        let mut swings_checked = 0;
        for _ in 0..100 {
            let input =
                GaitInput { q: &q0, estimate: &estimate, command, settle: false, dt: 0.02, terrain: Some(&view) };
            let out = gait.step(&input);
            for leg in (0..4).filter(|&l| gait.in_swing[l]) {
                let in_level = tilt * model.foot_position(&out.q, leg).unwrap();
                let off = (in_level - gait.feet[leg]).norm();
                assert!(off < 1e-3, "leg {leg}: {off} m off the plan");
                swings_checked += 1;
            }
        }
        assert!(swings_checked > 50, "{swings_checked}");
    }

    #[test]
    fn a_lost_height_map_slows_the_trot_and_says_so() {
        let map = crate::terrain::tests::memory_of(|_, _| 0.0, (0.0, 0.0));
        let mut gait = TrotGait::new(RobotModel::tutu(), config()).unwrap();
        run_on(&mut gait, &map, Vector3::new(0.8, 0.0, 0.0), 1.0);
        assert_eq!(gait.terrain_mode(), TerrainMode::Perceptive);
        let out = run(&mut gait, Vector3::new(0.8, 0.0, 0.0), 2.0);
        assert!(!out.is_empty());
        assert_eq!(gait.terrain_mode(), TerrainMode::Lost);
        assert!(gait.smoothed.xy().norm() <= gait.config.blind_speed + 1e-9, "{}", gait.smoothed);
    }

    #[test]
    fn bad_parameters_are_refused_by_name() {
        let err = TrotGait::new(RobotModel::tutu(), GaitConfig { duty: 0.95, ..config() }).unwrap_err();
        assert!(err.contains("gait.duty"), "{err}");
    }
}
