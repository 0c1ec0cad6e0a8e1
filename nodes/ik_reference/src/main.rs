//! ik_reference node: the I/O shell around `IkReferenceCore`. Each request on
//! `/ik_reference/request` (a `HandTarget` in the base frame of the standing robot) is answered on
//! `/behavior/reference` with a reference the arbiter plays by name (`play --motion <name>`), or
//! refused with the reason in `/ik_reference/status` (after each request, and at its declared
//! rate).

use std::time::Instant;

use abot_msgs::abot_msgs::msg::{HandTarget, IkStatus, MotionReference};
use abot_msgs::time::Nanos;
use abot_msgs::topics;
use abot_runtime::node_main::{NodeMain, Schedule, Tick};
use abot_runtime::{run_node, DdsNode, Parameters, Publisher, Subscription};
use anyhow::Result;
use ik_reference::{IkConfig, IkReferenceCore};

struct IkNode {
    core: IkReferenceCore,
    requests: Subscription<HandTarget>,
    motion: Publisher<MotionReference>,
    status: Publisher<IkStatus>,
    /// The last request's solve and trajectory time, ms (the core is deterministic; the shell times it).
    solve_time_ms: f64,
    /// When the status went out last: it is due a period later (at once after a stall).
    last_status: Option<Nanos>,
}

impl NodeMain for IkNode {
    const NAME: &'static str = "ik_reference";
    type Config = IkReferenceCore;

    fn configure(p: &mut Parameters) -> Result<IkReferenceCore> {
        let model = p.robot()?;
        let config: IkConfig = p.get("ik", IkConfig::default())?;
        IkReferenceCore::new(model, config, p.frames().clone()).map_err(|e| anyhow::anyhow!("parameter `ik`: {e}"))
    }

    fn connect(core: IkReferenceCore, node: &mut DdsNode) -> Result<Self> {
        Ok(IkNode {
            // Targets may come from outside the graph (a planner, `ros2 topic pub`).
            requests: Subscription::on(node, topics::IK_REQUEST, 10)?,
            motion: Publisher::on(node, topics::BEHAVIOR_REFERENCE)?,
            status: Publisher::on(node, topics::IK_STATUS)?,
            core,
            solve_time_ms: 0.0,
            last_status: None,
        })
    }

    fn schedule(&self, _sim_clock: bool) -> Schedule {
        // Requests are rare (one per handshake); the node looks for them at the decision rate.
        Schedule::Rate(self.core.rate_hz())
    }

    fn tick(&mut self, tick: &Tick) {
        let (now, core) = (tick.now, &mut self.core);
        let mut answered = false;
        let mut motions = Vec::new();
        let solve_time_ms = &mut self.solve_time_ms;
        self.requests.for_each(|request| {
            answered = true;
            let started = Instant::now();
            let result = core.on_request(&request, now);
            *solve_time_ms = started.elapsed().as_secs_f64() * 1e3;
            let reference = result.map_err(|e| format!("request refused: {e}"))?;
            log::info!(
                "`{}`: {} frames, residual {:.1} mm, {:.2} ms",
                reference.name,
                reference.frames.len(),
                core.status().residual_m * 1e3,
                *solve_time_ms
            );
            motions.push(reference);
            Ok(())
        });
        for reference in motions {
            self.motion.publish(reference);
        }
        let period = topics::IK_STATUS.rate_hz.map_or(0, |hz| (1e9 / hz) as Nanos);
        if answered || self.last_status.is_none_or(|last| now - last >= period) {
            self.last_status = Some(now);
            let mut out = self.core.status().clone();
            out.header.stamp = abot_msgs::time::to_ros_time(now);
            out.solve_time_ms = self.solve_time_ms;
            out.inputs = vec![self.requests.stats()];
            self.status.publish(out);
        }
    }
}

fn main() -> std::process::ExitCode {
    run_node::<IkNode>()
}
