//! motion_tracker node: the I/O shell around `TrackerCore`, ticking at the decision rate (§4.2:
//! 50 Hz). On sim time each tick waits (bounded) for the robot state of that instant.

use std::path::Path;

use abot_msgs::abot_msgs::msg::{BehaviorState, JointTargets, LowState, MotionReference, TrackingStatus};
use abot_msgs::time::from_ros_time;
use abot_msgs::topics;
use abot_runtime::node_main::{NodeMain, Schedule, Tick};
use abot_runtime::{run_node, DdsNode, Parameters, Publisher, Subscription};
use anyhow::{bail, Result};
use motion_tracker::flow::FlowPolicy;
use motion_tracker::tracker::{Backend, FlowState, TrackerCore};
use motion_tracker::Library;

struct Tracker {
    core: TrackerCore,
    lowstate: Subscription<LowState>,
    behavior: Subscription<BehaviorState>,
    requests: Subscription<MotionReference>,
    targets: Publisher<JointTargets>,
    status: Publisher<TrackingStatus>,
}

/// The policies' engine: parameters `engine` (`tract`, the default, or `onnxruntime`) and
/// `onnxruntime_library` (default: `ORT_DYLIB_PATH`, else the venv's onnxruntime wheel).
fn engine(p: &mut Parameters) -> Result<abot_policy::Engine> {
    let name: String = p.get("engine", "tract".to_string())?;
    let library: Option<String> = p.get("onnxruntime_library", None)?;
    abot_policy::Engine::parse(&name, library.as_deref().map(Path::new))
        .map_err(|e| anyhow::anyhow!("parameter `engine`: {e}"))
}

impl NodeMain for Tracker {
    const NAME: &'static str = "motion_tracker";
    type Config = TrackerCore;

    fn configure(p: &mut Parameters) -> Result<TrackerCore> {
        let model = p.robot()?;
        let library = Library::load(Path::new(&p.get("motions", "motions".to_string())?), &model)?;
        let rate_hz = model.profile().rates.decision_hz;
        // The `flow` backend's policy folder and noise seed, declared whatever the backend.
        let folder: String = p.get("policy", "policies/tracking_random".to_string())?;
        let seed: u64 = p.get("seed", 0)?;
        let engine = engine(p)?;
        let backend = match p.get("backend", "reference".to_string())?.as_str() {
            "reference" => {
                Backend::Reference { kp: model.profile().gains.stand.kp, kd: model.profile().gains.stand.kd }
            }
            "flow" => {
                let policy =
                    FlowPolicy::load_with(Path::new(&folder), &model, seed, &engine).map_err(anyhow::Error::msg)?;
                log::info!("flow policy on {}", engine.name());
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
        Ok(TrackerCore::new(model, library, backend, rate_hz))
    }

    fn connect(core: TrackerCore, node: &mut DdsNode) -> Result<Self> {
        log::info!("motion tracker ready: {} clips", core.library().clips.len());
        Ok(Tracker {
            lowstate: Subscription::on(node, topics::LOWSTATE, 10)?,
            behavior: Subscription::on(node, topics::BEHAVIOR_STATE, 10)?,
            // Requests may come from outside the graph (an agent, a text-to-motion model).
            requests: Subscription::on(node, topics::MOTION_REQUEST, 10)?,
            targets: Publisher::on(node, topics::JOINT_TARGETS_TRACKING)?,
            status: Publisher::on(node, topics::TRACKING_STATUS)?,
            core,
        })
    }

    fn schedule(&self, _sim_clock: bool) -> Schedule {
        Schedule::Rate(self.core.rate_hz())
    }

    fn tick(&mut self, tick: &Tick) {
        let (now, core) = (tick.now, &mut self.core);
        self.lowstate.feed_until(
            now,
            tick.sync_wait,
            |s| from_ros_time(&s.header.stamp),
            |s| {
                core.on_lowstate(s, now);
                Ok(())
            },
        );
        self.behavior.drain().iter().for_each(|state| core.on_behavior_state(state));
        self.requests.for_each(|request| {
            // (The status names the clip from the next tick on.)
            let name = request.name.clone();
            core.on_request(request, now).map_err(|e| format!("request refused: {e}"))?;
            log::info!("playing `{name}`");
            Ok(())
        });
        if let Some(t) = core.step(now) {
            self.targets.publish(t);
            let mut out = core.status().clone();
            out.inputs = vec![self.lowstate.stats(), self.behavior.stats(), self.requests.stats()];
            self.status.publish(out);
        }
    }
}

fn main() -> std::process::ExitCode {
    run_node::<Tracker>()
}
