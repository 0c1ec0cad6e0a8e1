//! motion_tracker node: the I/O shell around `TrackerCore`, ticking at the decision rate (§4.2:
//! 50 Hz). On sim time each tick waits (bounded) for the robot state of that instant.

use abot_msgs::abot_msgs::msg::{BehaviorState, JointTargets, LowState, MotionReference, TrackingStatus};
use abot_msgs::time::from_ros_time;
use abot_msgs::topics;
use abot_runtime::node_main::{NodeMain, Schedule, Tick};
use abot_runtime::{run_node, DdsNode, Parameters, Publisher, Subscription};
use anyhow::Result;
use motion_tracker::tracker::TrackerCore;

struct Tracker {
    core: TrackerCore,
    lowstate: Subscription<LowState>,
    behavior: Subscription<BehaviorState>,
    requests: Subscription<MotionReference>,
    targets: Publisher<JointTargets>,
    status: Publisher<TrackingStatus>,
}

impl NodeMain for Tracker {
    const NAME: &'static str = "motion_tracker";
    type Config = TrackerCore;

    fn configure(p: &mut Parameters) -> Result<TrackerCore> {
        motion_tracker::params::core(p)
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
