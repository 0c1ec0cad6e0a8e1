//! The `go2` backend's protocol: Unitree's low-level interface (`unitree_go/LowCmd` on `rt/lowcmd`,
//! `unitree_go/LowState` on `rt/lowstate`, the layouts of `msgs/std/unitree_go`), turned into the
//! bridge's own `LowCmd`/`LowState` and back. Pure: the node's shell does the DDS.
//!
//! - Motors: slot `i` of both messages is joint `i` of the robot profile's `motor_order` (Unitree's
//!   FR, FL, RR, RL order); the 8 slots past the 12 legs' motors are sent off.
//! - A command is `level_flag` 0xFF (low level) with head 0xFE 0xEF, each leg motor in servo mode
//!   (0x01: the drive's PD on q, dq, kp, kd, tau) or off (0x00: no torque) when the bridge is
//!   passive, and the CRC Unitree's SDK 2 computes (`crc32_core`) over the command's C layout.
//! - `reserve`, which the robot does not read, carries the `tick` of the state the command answers:
//!   the lockstep sim advances on the command of its own tick (as on `/tutu/lowcmd`'s `seq`).
//! - A state's time is the caller's: the robot's `tick` counts its own milliseconds, so on the wall
//!   clock the shell stamps a state when it arrives; the lockstep sim counts its sim time in `tick`.
//! - Foot forces are the robot's int16 counts times the profile's `foot_force_n_per_count`.

use abot_msgs::abot_msgs::msg as abot;
use abot_msgs::builtin_interfaces::msg::Time;
use abot_msgs::geometry_msgs::msg::{Quaternion, Vector3};
use abot_msgs::std_msgs::msg::Header;
use abot_msgs::unitree_go::msg::{LowCmd, LowState, MotorCmd};

/// The first two bytes of every frame (Unitree SDK 2).
pub const HEAD: [u8; 2] = [0xFE, 0xEF];
/// `level_flag` of a low-level command.
pub const LOWLEVEL: u8 = 0xFF;
/// Motor mode: the drive's PD (`kp (q − q_meas) + kd (dq − dq_meas) + tau`).
pub const MOTOR_SERVO: u8 = 0x01;
/// Motor mode: off, no torque.
pub const MOTOR_OFF: u8 = 0x00;
/// Motor slots of the interface (`MotorCmd[20]`); the legs use the first 12.
pub const SLOTS: usize = 20;
/// The legs' motors.
pub const LEG_MOTORS: usize = 12;
/// Size of `LowCmd` in the C layout the SDK's CRC reads (its `LowCmd_` struct, natural alignment).
pub const LOWCMD_BYTES: usize = 812;

/// `LowCmd` in the SDK's C layout, little-endian: the bytes its CRC covers (all but the last 4, the
/// CRC itself).
pub fn pack_lowcmd(cmd: &LowCmd) -> [u8; LOWCMD_BYTES] {
    let mut out = [0u8; LOWCMD_BYTES];
    let mut w = Writer { out: &mut out, at: 0 };
    w.bytes(&cmd.head);
    w.bytes(&[cmd.level_flag, cmd.frame_reserve]);
    cmd.sn.iter().chain(&cmd.version).for_each(|v| w.u32(*v));
    w.bytes(&cmd.bandwidth.to_le_bytes());
    w.align(4);
    for m in &cmd.motor_cmd {
        w.bytes(&[m.mode]);
        w.align(4);
        [m.q, m.dq, m.tau, m.kp, m.kd].iter().for_each(|v| w.u32(v.to_bits()));
        m.reserve.iter().for_each(|v| w.u32(*v));
    }
    w.bytes(&[cmd.bms_cmd.off]);
    w.bytes(&cmd.bms_cmd.reserve);
    w.bytes(&cmd.wireless_remote);
    w.bytes(&cmd.led);
    w.bytes(&cmd.fan);
    w.bytes(&[cmd.gpio]);
    w.align(4);
    w.u32(cmd.reserve);
    w.u32(cmd.crc);
    debug_assert_eq!(w.at, LOWCMD_BYTES);
    out
}

struct Writer<'a> {
    out: &'a mut [u8],
    at: usize,
}

impl Writer<'_> {
    fn bytes(&mut self, b: &[u8]) {
        self.out[self.at..self.at + b.len()].copy_from_slice(b);
        self.at += b.len();
    }
    fn u32(&mut self, v: u32) {
        self.bytes(&v.to_le_bytes());
    }
    fn align(&mut self, to: usize) {
        self.at = self.at.div_ceil(to) * to;
    }
}

/// Unitree's `crc32_core` over `bytes` read as little-endian 32-bit words (a trailing partial
/// word is ignored, as the SDK's word count does): each word's bits from the most significant on,
/// polynomial 0x04C11DB7 from 0xFFFFFFFF with no final XOR, i.e. CRC-32/MPEG-2 over each word's
/// big-endian bytes.
pub fn crc32_core(bytes: &[u8]) -> u32 {
    const MPEG2: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_MPEG_2);
    let mut digest = MPEG2.digest();
    for word in bytes.chunks_exact(4) {
        digest.update(&[word[3], word[2], word[1], word[0]]);
    }
    digest.finalize()
}

/// The CRC a command must carry (the SDK's `get_crc`).
pub fn lowcmd_crc(cmd: &LowCmd) -> u32 {
    crc32_core(&pack_lowcmd(cmd)[..LOWCMD_BYTES - 4])
}

/// What the backend needs of the robot: its profile's foot order and force scale.
#[derive(Debug, Clone)]
pub struct Go2Protocol {
    /// URDF links of `foot_force[0..4]` (the profile's `foot_order`).
    pub foot_names: Vec<String>,
    /// N per count of `foot_force`.
    pub foot_force_n_per_count: f64,
}

impl Go2Protocol {
    /// The robot's command for the bridge's `LowCmd` (motors in the robot's order), CRC included.
    pub fn command(&self, cmd: &abot::LowCmd) -> LowCmd {
        let servo = cmd.mode == abot::LowCmd::MODE_SERVO;
        let mut out = LowCmd {
            head: HEAD,
            level_flag: LOWLEVEL,
            // The state this command answers (see the module's notes).
            reserve: cmd.seq,
            ..Default::default()
        };
        for (slot, m) in cmd.motor_cmd.iter().enumerate().take(LEG_MOTORS) {
            if servo {
                out.motor_cmd[slot] = MotorCmd {
                    mode: MOTOR_SERVO,
                    q: m.q as f32,
                    dq: m.dq as f32,
                    tau: m.tau_ff as f32,
                    kp: m.kp as f32,
                    kd: m.kd as f32,
                    reserve: [0; 3],
                };
            }
        }
        out.crc = lowcmd_crc(&out);
        out
    }

    /// The robot's state as the bridge's `LowState`, stamped `stamp`. Refused when it is not a
    /// low-level state or holds non-finite values.
    pub fn state(&self, s: &LowState, stamp: Time) -> Result<abot::LowState, String> {
        if s.head != HEAD {
            return Err(format!("head {:02X?}, not {HEAD:02X?}", s.head));
        }
        let imu = &s.imu_state;
        let motors = &s.motor_state[..LEG_MOTORS];
        let floats = imu
            .quaternion
            .iter()
            .chain(&imu.gyroscope)
            .chain(&imu.accelerometer)
            .chain(motors.iter().flat_map(|m| [&m.q, &m.dq, &m.tau_est]));
        if let Some(bad) = floats.copied().find(|v| !v.is_finite()) {
            return Err(format!("a non-finite value ({bad})"));
        }
        let [w, x, y, z] = imu.quaternion.map(f64::from);
        let vector = |v: [f32; 3]| Vector3 { x: v[0].into(), y: v[1].into(), z: v[2].into() };
        Ok(abot::LowState {
            header: Header { stamp, frame_id: "base".into() },
            seq: s.tick,
            motor_state: std::array::from_fn(|slot| abot::MotorState {
                q: motors[slot].q.into(),
                dq: motors[slot].dq.into(),
                tau_est: motors[slot].tau_est.into(),
                temperature: motors[slot].temperature.into(),
            }),
            imu_orientation: Quaternion { x, y, z, w },
            imu_angular_velocity: vector(imu.gyroscope),
            imu_linear_acceleration: vector(imu.accelerometer),
            foot_force: s.foot_force.map(|f| f64::from(f) * self.foot_force_n_per_count),
            foot_names: std::array::from_fn(|k| self.foot_names.get(k).cloned().unwrap_or_default()),
        })
    }
}
