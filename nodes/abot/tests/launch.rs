//! `abot launch` on the two-node ping/echo graph: both start and talk, Ctrl-C stops both cleanly,
//! killing a required node stops the graph with a non-zero exit, a bad parameter fails the graph
//! with the parameter's name.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

use abot_runtime::dds::DomainLease;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

struct Launch {
    child: Child,
    lines: Receiver<String>,
    seen: Vec<String>,
    _lease: DomainLease,
}

impl Launch {
    fn start(config: &str) -> Launch {
        let lease = DomainLease::acquire().unwrap();
        let run_dir = std::env::temp_dir().join(format!("abot-launch-test-{}-{}", std::process::id(), lease.domain));
        let mut child = Command::new(env!("CARGO_BIN_EXE_abot"))
            .args(["launch", config, "--run-dir"])
            .arg(&run_dir)
            .current_dir(root())
            .env("ROS_DOMAIN_ID", lease.domain.to_string())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let (tx, lines) = channel();
        for stream in [
            Box::new(child.stdout.take().unwrap()) as Box<dyn std::io::Read + Send>,
            Box::new(child.stderr.take().unwrap()),
        ] {
            let tx = tx.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(stream).lines().map_while(Result::ok) {
                    let _ = tx.send(line);
                }
            });
        }
        Launch { child, lines, seen: Vec::new(), _lease: lease }
    }

    /// Waits for a line containing `text`; returns it.
    fn wait_for(&mut self, text: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        if let Some(line) = self.seen.iter().find(|l| l.contains(text)) {
            return line.clone();
        }
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if line.contains(text) {
                        return line;
                    }
                }
                Err(_) => break,
            }
        }
        panic!("no line with {text:?} within {timeout:?}; output so far:\n{}", self.seen.join("\n"));
    }

    fn pid_of(&mut self, node: &str) -> i32 {
        let line = self.wait_for(&format!("started {node} pid="), Duration::from_secs(10));
        line.rsplit("pid=").next().unwrap().trim().parse().unwrap()
    }

    fn wait_exit(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                // Keep the rest of the output for assertions.
                while let Ok(line) = self.lines.recv_timeout(Duration::from_millis(200)) {
                    self.seen.push(line);
                }
                return status;
            }
            assert!(Instant::now() < deadline, "launcher still running after {timeout:?}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

fn alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks that the process exists.
    unsafe { libc::kill(pid, 0) == 0 }
}

#[test]
fn ctrl_c_stops_both_nodes_cleanly() {
    let mut launch = Launch::start("launch_configs/ping_echo.yaml");
    let (echo, ping) = (launch.pid_of("echo"), launch.pid_of("ping"));
    // Both are up and talking to each other over DDS.
    launch.wait_for("echo found", Duration::from_secs(30));
    // SAFETY: SIGINT to the launcher, as a terminal's Ctrl-C would send.
    unsafe { libc::kill(launch.child.id() as i32, libc::SIGINT) };
    let status = launch.wait_exit(Duration::from_secs(15));
    assert!(status.success(), "launcher exit {status:?}:\n{}", launch.seen.join("\n"));
    assert!(!alive(echo) && !alive(ping), "nodes left running");
    launch.wait_for("graph stopped on request", Duration::from_secs(1));
    // The ping node reports real round trips before it stops.
    launch.wait_for("round trip median", Duration::from_secs(1));
}

#[test]
fn killing_a_required_node_stops_the_graph_with_failure() {
    let mut launch = Launch::start("launch_configs/ping_echo.yaml");
    let (echo, ping) = (launch.pid_of("echo"), launch.pid_of("ping"));
    launch.wait_for("echo found", Duration::from_secs(30));
    // SAFETY: kill the echo node outright, as a crash would.
    unsafe { libc::kill(echo, libc::SIGKILL) };
    let status = launch.wait_exit(Duration::from_secs(15));
    assert!(!status.success(), "the graph must fail when a required node dies");
    assert!(!alive(ping), "the other node must be stopped");
    launch.wait_for("required node `echo` failed (killed by signal 9)", Duration::from_secs(1));
}

#[test]
fn a_bad_parameter_fails_the_graph_naming_it() {
    let mut launch = Launch::start("tests/fixtures/launch/bad_param.yaml");
    let status = launch.wait_exit(Duration::from_secs(15));
    assert!(!status.success());
    launch.wait_for("unknown parameter `sub_topc`", Duration::from_secs(1));
}

#[test]
fn a_graph_beyond_discovery_limits_is_refused_before_start() {
    let mut launch = Launch::start("tests/fixtures/launch/too_many_participants.yaml");
    let status = launch.wait_exit(Duration::from_secs(5));
    assert!(!status.success());
    launch.wait_for("13 DDS participants", Duration::from_secs(1));
    assert!(!launch.seen.iter().any(|l| l.contains("started big")));
}
