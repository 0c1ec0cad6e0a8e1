//! `abot launch` on the two-node ping/echo graph: both start and talk, Ctrl-C stops both cleanly,
//! killing a required node stops the graph with a non-zero exit, a bad parameter fails the graph
//! with the parameter's name.

use std::path::Path;
use std::time::Duration;

use abot_integration::graph::GraphRun;

fn launch(config: &str) -> GraphRun {
    GraphRun::start_with(Path::new(env!("CARGO_BIN_EXE_abot")), config, &[])
}

fn alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks that the process exists.
    unsafe { libc::kill(pid, 0) == 0 }
}

#[test]
fn ctrl_c_stops_both_nodes_cleanly() {
    let mut graph = launch("launch_configs/ping_echo.yaml");
    let (echo, ping) = (graph.pid_of("echo"), graph.pid_of("ping"));
    // Both are up and talking to each other over DDS: a timed sample has come back. (Interrupting
    // right at discovery would stop the echo before the ping's first sample returns.)
    graph.wait_for("first round trip", Duration::from_secs(30));
    graph.interrupt();
    let status = graph.wait_exit(Duration::from_secs(15));
    assert!(status.success(), "launcher exit {status:?}:\n{}", graph.dump());
    assert!(!alive(echo) && !alive(ping), "nodes left running");
    graph.wait_for("graph stopped on request", Duration::from_secs(1));
    // The ping node reports real round trips before it stops.
    graph.wait_for("round trip median", Duration::from_secs(1));
}

#[test]
fn killing_a_required_node_stops_the_graph_with_failure() {
    let mut graph = launch("launch_configs/ping_echo.yaml");
    let (echo, ping) = (graph.pid_of("echo"), graph.pid_of("ping"));
    graph.wait_for("echo found", Duration::from_secs(30));
    // SAFETY: kill the echo node outright, as a crash would.
    unsafe { libc::kill(echo, libc::SIGKILL) };
    let status = graph.wait_exit(Duration::from_secs(15));
    assert!(!status.success(), "the graph must fail when a required node dies");
    assert!(!alive(ping), "the other node must be stopped");
    graph.wait_for("required node `echo` failed (killed by signal 9)", Duration::from_secs(1));
}

#[test]
fn a_bad_parameter_fails_the_graph_naming_it() {
    let mut graph = launch("tests/fixtures/launch/bad_param.yaml");
    let status = graph.wait_exit(Duration::from_secs(15));
    assert!(!status.success());
    graph.wait_for("unknown parameter `sub_topc`", Duration::from_secs(1));
}

#[test]
fn a_graph_beyond_discovery_limits_is_refused_before_start() {
    let mut graph = launch("tests/fixtures/launch/too_many_participants.yaml");
    let status = graph.wait_exit(Duration::from_secs(5));
    assert!(!status.success());
    graph.wait_for("13 DDS participants", Duration::from_secs(1));
    assert!(!graph.output.iter().any(|l| l.contains("started big")));
}
