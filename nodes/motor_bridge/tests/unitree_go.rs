//! The go2 backend's protocol: the command's C layout, Unitree's CRC, and the conversions.

use abot_msgs::abot_msgs::msg as abot;
use abot_msgs::builtin_interfaces::msg::Time;
use abot_msgs::unitree_go::msg::{LowCmd, LowState};
use abot_robot::RobotModel;
use motor_bridge::unitree_go::{
    crc32_core, lowcmd_crc, pack_lowcmd, Go2Protocol, HEAD, LEG_MOTORS, LOWCMD_BYTES, LOWLEVEL, MOTOR_OFF, MOTOR_SERVO,
};

/// `crc32_core` as Unitree's SDK 2 documents it, bit by bit over 32-bit words: the oracle.
fn sdk_crc32_core(words: &[u32]) -> u32 {
    let mut crc: u32 = 0xFFFF_FFFF;
    for &data in words {
        for bit in (0..32).rev() {
            crc = if crc & 0x8000_0000 != 0 { (crc << 1) ^ 0x04C1_1DB7 } else { crc << 1 };
            if data >> bit & 1 == 1 {
                crc ^= 0x04C1_1DB7;
            }
        }
    }
    crc
}

/// A command with every field set to something distinct (the same one as
/// tests/python/test_unitree_go.py's `sample_command`).
fn sample_command() -> LowCmd {
    let mut cmd =
        LowCmd { head: HEAD, level_flag: LOWLEVEL, frame_reserve: 3, bandwidth: 0x3AC0, gpio: 1, ..Default::default() };
    cmd.sn = [0x0102_0304, 7];
    cmd.version = [11, 12];
    for (k, m) in cmd.motor_cmd.iter_mut().enumerate() {
        let k = k as f32;
        m.mode = if k < 12.0 { MOTOR_SERVO } else { MOTOR_OFF };
        (m.q, m.dq, m.tau, m.kp, m.kd) = (0.1 * k, -0.2 * k, 0.5, 40.0 + k, 1.0);
        m.reserve = [k as u32, 0, 9];
    }
    cmd.bms_cmd.off = 0;
    cmd.bms_cmd.reserve = [1, 2, 3];
    cmd.wireless_remote = std::array::from_fn(|i| i as u8);
    cmd.led = std::array::from_fn(|i| 100 + i as u8);
    cmd.fan = [5, 6];
    cmd.reserve = 4242;
    cmd
}

#[test]
fn the_crc_is_unitrees_crc32_core_over_the_commands_c_layout() {
    // The library's CRC-32/MPEG-2 is the catalogue's (check value of "123456789").
    assert_eq!(crc::Crc::<u32>::new(&crc::CRC_32_MPEG_2).checksum(b"123456789"), 0x0376_E6E7);
    let cmd = sample_command();
    let bytes = pack_lowcmd(&cmd);
    let words: Vec<u32> = bytes.chunks_exact(4).map(|w| u32::from_le_bytes(w.try_into().unwrap())).collect();
    assert_eq!(words.len(), LOWCMD_BYTES / 4);
    // The SDK: crc32_core((uint32_t*)&cmd, (sizeof(LowCmd_) >> 2) - 1).
    assert_eq!(lowcmd_crc(&cmd), sdk_crc32_core(&words[..words.len() - 1]));
    assert_eq!(crc32_core(&bytes[..8]), sdk_crc32_core(&words[..2]));
    // Agreed with the sim's own implementation (Python, table-driven): the same value there.
    assert_eq!(lowcmd_crc(&cmd), 0x5A0C_8EFD, "got 0x{:08X}", lowcmd_crc(&cmd));
    // Any changed field changes it.
    let mut other = cmd.clone();
    other.motor_cmd[11].kd = 1.5;
    assert_ne!(lowcmd_crc(&other), lowcmd_crc(&cmd));
}

#[test]
fn the_c_layout_puts_each_field_where_the_sdks_struct_has_it() {
    let cmd = sample_command();
    let b = pack_lowcmd(&cmd);
    let u32_at = |at: usize| u32::from_le_bytes(b[at..at + 4].try_into().unwrap());
    let f32_at = |at: usize| f32::from_bits(u32_at(at));
    assert_eq!(&b[0..4], &[0xFE, 0xEF, 0xFF, 3]);
    assert_eq!((u32_at(4), u32_at(8), u32_at(12), u32_at(16)), (0x0102_0304, 7, 11, 12));
    assert_eq!(u16::from_le_bytes([b[20], b[21]]), 0x3AC0);
    // motor_cmd[k] at 24 + 36 k: mode, 3 bytes of padding, five floats, three words.
    for k in [0usize, 5, 19] {
        let at = 24 + 36 * k;
        assert_eq!(b[at], cmd.motor_cmd[k].mode);
        assert_eq!(f32_at(at + 4), cmd.motor_cmd[k].q);
        assert_eq!(f32_at(at + 16), cmd.motor_cmd[k].kp);
        assert_eq!(u32_at(at + 24), k as u32);
        assert_eq!(u32_at(at + 32), 9);
    }
    assert_eq!(&b[744..748], &[0, 1, 2, 3]);
    assert_eq!((b[748], b[787], b[788], b[799]), (0, 39, 100, 111));
    assert_eq!((&b[800..802], b[802]), (&[5u8, 6][..], 1));
    assert_eq!((u32_at(804), u32_at(808)), (4242, 0));
}

fn protocol() -> Go2Protocol {
    let model = RobotModel::from_urdf_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/tutu.urdf")).unwrap();
    let profile = model.profile();
    Go2Protocol {
        foot_names: profile.foot_order.clone(),
        foot_force_n_per_count: profile.unitree_go.expect("the profile's unitree_go section").foot_force_n_per_count,
    }
}

#[test]
fn the_profiles_motor_order_is_unitrees_slot_order() {
    // Unitree's leg motor indices: FR 0-2, FL 3-5, RR 6-8, RL 9-11, each hip, thigh, calf.
    let model = RobotModel::from_urdf_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/tutu.urdf")).unwrap();
    let expected: Vec<String> = ["FR", "FL", "RR", "RL"]
        .iter()
        .flat_map(|leg| ["hip", "thigh", "calf"].map(|j| format!("{leg}_{j}_joint")))
        .collect();
    assert_eq!(model.motor_order(), &expected[..]);
    assert_eq!(model.profile().foot_order, ["FR_foot", "FL_foot", "RR_foot", "RL_foot"]);
}

#[test]
fn a_servo_command_goes_out_per_motor_with_its_crc_and_the_tick_it_answers() {
    let mut cmd = abot::LowCmd { seq: 1234, mode: abot::LowCmd::MODE_SERVO, ..Default::default() };
    for (k, m) in cmd.motor_cmd.iter_mut().enumerate() {
        (m.q, m.dq, m.kp, m.kd, m.tau_ff) = (k as f64 * 0.1, 0.5, 40.0, 1.0, -2.0);
    }
    let out = protocol().command(&cmd);
    assert_eq!((out.head, out.level_flag, out.reserve), (HEAD, LOWLEVEL, 1234));
    assert_eq!(out.crc, lowcmd_crc(&out));
    for k in 0..LEG_MOTORS {
        let m = &out.motor_cmd[k];
        assert_eq!(
            (m.mode, m.q, m.dq, m.kp, m.kd, m.tau),
            (MOTOR_SERVO, (k as f64 * 0.1) as f32, 0.5, 40.0, 1.0, -2.0)
        );
    }
    assert!(out.motor_cmd[LEG_MOTORS..].iter().all(|m| m.mode == MOTOR_OFF && m.kp == 0.0 && m.kd == 0.0));

    let passive = protocol().command(&abot::LowCmd { mode: abot::LowCmd::MODE_PASSIVE, ..cmd });
    assert!(passive.motor_cmd.iter().all(|m| m.mode == MOTOR_OFF && m.kp == 0.0 && m.kd == 0.0 && m.tau == 0.0));
    assert_eq!(passive.crc, lowcmd_crc(&passive));
}

fn sample_state() -> LowState {
    let mut s = LowState { head: HEAD, level_flag: LOWLEVEL, tick: 5000, ..Default::default() };
    s.imu_state.quaternion = [0.9, 0.1, 0.2, 0.3];
    s.imu_state.gyroscope = [1.0, 2.0, 3.0];
    s.imu_state.accelerometer = [0.1, 0.2, 9.8];
    for (k, m) in s.motor_state.iter_mut().enumerate() {
        (m.q, m.dq, m.tau_est, m.temperature) = (k as f32, -(k as f32), 0.5, 40);
    }
    s.foot_force = [10, 20, 30, -4];
    s
}

#[test]
fn a_state_becomes_the_bridges_low_state_motor_by_motor() {
    let stamp = Time { sec: 5, nanosec: 0 };
    let out = protocol().state(&sample_state(), stamp.clone()).unwrap();
    assert_eq!((out.header.stamp, out.seq), (stamp, 5000));
    let q = &out.imu_orientation;
    assert_eq!(([q.w, q.x, q.y, q.z]), [0.9f32, 0.1, 0.2, 0.3].map(f64::from));
    assert_eq!(out.imu_angular_velocity.z, 3.0);
    assert_eq!(out.imu_linear_acceleration.z, f64::from(9.8f32));
    for (k, m) in out.motor_state.iter().enumerate() {
        assert_eq!((m.q, m.dq, m.tau_est, m.temperature), (k as f64, -(k as f64), 0.5, 40.0));
    }
    assert_eq!(out.foot_force, [10.0, 20.0, 30.0, -4.0]);
    assert_eq!(out.foot_names, ["FR_foot", "FL_foot", "RR_foot", "RL_foot"]);
}

#[test]
fn a_state_that_is_not_a_low_level_frame_or_not_finite_is_refused() {
    let stamp = Time::default();
    let mut s = sample_state();
    s.head = [0, 0];
    assert!(protocol().state(&s, stamp.clone()).unwrap_err().contains("head"));
    let mut s = sample_state();
    s.motor_state[7].dq = f32::NAN;
    assert!(protocol().state(&s, stamp.clone()).unwrap_err().contains("non-finite"));
    let mut s = sample_state();
    s.imu_state.quaternion[0] = f32::INFINITY;
    assert!(protocol().state(&s, stamp).is_err());
    // The slots past the legs are not read.
    let mut s = sample_state();
    s.motor_state[15].q = f32::NAN;
    assert!(protocol().state(&s, Time::default()).is_ok());
}
