//! motion_tracker node: the I/O shell around `TrackerCore`, ticking at 50 Hz (§4.2). On sim time
//! each tick waits (bounded) for the robot state of that instant, so lockstep runs repeat.

use std::path::Path;
use std::time::Duration;

use abot_msgs::abot_msgs::msg::{BehaviorState, JointTargets, LowState, MotionReference, TrackingStatus};
use abot_robot::RobotModel;
use abot_runtime::rate::RateLoop;
use abot_runtime::time::from_ros_time;
use abot_runtime::{qos, NodeSetup, Publisher, Shell, Subscription};
use anyhow::{bail, Context, Result};
use motion_tracker::flow::FlowPolicy;
use motion_tracker::tracker::{Backend, FlowState, TrackerCore};
use motion_tracker::Library;

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("motion_tracker: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> Result<()> {
    let mut setup = NodeSetup::from_args("motion_tracker")?;
    let p = &mut setup.params;
    let urdf: String = p.get("urdf", "urdf/tutu.urdf".to_string())?;
    let motions: String = p.get("motions", "motions".to_string())?;
    let backend_name: String = p.get("backend", "reference".to_string())?;
    let policy: String = p.get("policy", "policies/tracking_random".to_string())?;
    let seed: u64 = p.get("seed", 0)?;
    let kp = p.get_in_range("reference_kp", 40.0, 0.0, 200.0)?;
    let kd = p.get_in_range("reference_kd", 1.0, 0.0, 20.0)?;
    let rate_hz = p.get_in_range("rate_hz", 50.0, 1.0, 1000.0)?;
    let sync_timeout = Duration::from_secs_f64(p.get_in_range("sync_timeout_ms", 100.0, 1.0, 10_000.0)? / 1e3);
    setup.params.clone().finish()?;
    let model = RobotModel::from_urdf_file(&urdf).with_context(|| format!("loading {urdf}"))?;
    let library = Library::load(Path::new(&motions), &model)?;
    let backend = match backend_name.as_str() {
        "reference" => Backend::Reference { kp, kd },
        "flow" => {
            let policy = FlowPolicy::load(Path::new(&policy), &model, seed).map_err(anyhow::Error::msg)?;
            if (policy.contract.rate_hz - rate_hz).abs() > 1e-9 {
                bail!(
                    "policy contract: field `rate_hz`: {} Hz, the tracker runs at {rate_hz} Hz",
                    policy.contract.rate_hz
                );
            }
            Backend::Flow(Box::new(FlowState::new(policy)))
        }
        other => bail!("parameter `backend`: unknown backend `{other}` (reference, flow)"),
    };
    let mut core = TrackerCore::new(model, library, backend, rate_hz);

    let mut shell = Shell::start(&setup)?;
    let node = &mut shell.node;
    let mut lowstate = Subscription::<LowState>::new(node, "/lowstate", qos::ros_default())?;
    let mut behavior = Subscription::<BehaviorState>::new(node, "/behavior/state", qos::latched())?;
    // Requests may come from outside the graph (an agent, a text-to-motion model): any QoS.
    let mut requests = Subscription::<MotionReference>::from_any(node, "/motion_tracker/request", 10)?;
    let mut targets = Publisher::<JointTargets>::new(node, "/joint_targets/tracking", qos::command())?;
    let mut status = Publisher::<TrackingStatus>::new(node, "/motion_tracker/status", qos::ros_default())?;
    log::info!("motion tracker ready: backend `{backend_name}`, {} clips", core.library().clips.len());

    let mut rate = RateLoop::new(shell.clock.clone(), rate_hz);
    while !shell.should_stop() {
        let Some(tick) = rate.wait() else { continue };
        let now = if shell.clock.is_sim() { tick.deadline } else { shell.clock.now().unwrap_or(tick.deadline) };
        let wait = if shell.clock.is_sim() { sync_timeout } else { Duration::ZERO };
        lowstate.feed_until(now, wait, |s| from_ros_time(&s.header.stamp), |s| core.on_lowstate(s, now));
        for state in behavior.drain() {
            core.on_behavior_state(&state);
        }
        requests.for_each(|request| {
            core.on_request(request, now).map_err(|e| format!("request refused: {e}"))?;
            log::info!("playing `{}`", core.status().motion);
            Ok(())
        });
        if let Some(t) = core.step(now) {
            targets.publish(t);
            let mut out = core.status().clone();
            out.inputs = vec![lowstate.stats(), behavior.stats(), requests.stats()];
            status.publish(out);
        }
    }
    Ok(())
}
