//! Helpers for tests that cross a process or language boundary: the project's Python, per-test
//! DDS domains, loopback-pinned contexts.

use std::path::{Path, PathBuf};
use std::process::Command;

pub mod graph;
pub mod peer;

pub use abot_runtime::dds::DomainLease;

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").canonicalize().unwrap()
}

/// The project's Python interpreter (`.venv`, made by tools/setup-python.sh).
pub fn python() -> PathBuf {
    let venv = root().join(".venv/bin/python");
    assert!(venv.exists(), "{} is missing: run tools/setup-python.sh first", venv.display());
    venv
}

/// A command running one of the project's Python scripts with the message module on the path and
/// both DDS stacks of the Python side (rclpy's Fast DDS, cyclonedds) pinned to loopback.
pub fn python_script(script: &str) -> Command {
    let mut command = Command::new(python());
    command
        .arg(root().join(script))
        .env("PYTHONPATH", root().join("msgs/python"))
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .env("FASTDDS_DEFAULT_PROFILES_FILE", root().join("launch_configs/fastdds-loopback.xml"))
        .env("CYCLONEDDS_URI", format!("file://{}", root().join("launch_configs/cyclonedds-loopback.xml").display()))
        .env("PYTHONUNBUFFERED", "1");
    command
}

/// A ros2-client context on `domain`, loopback only.
pub fn loopback_context(domain: u16) -> ros2_client::Context {
    abot_runtime::dds::create_context(&abot_runtime::DdsConfig::loopback(), domain, "/abot_test")
        .expect("DDS context on loopback")
}

/// A ros2-client context on `domain`, loopback only, secured with `enclave` of `keystore`.
pub fn secure_context(domain: u16, keystore: &Path, enclave: &str) -> ros2_client::Context {
    let config = abot_runtime::DdsConfig {
        security: Some(abot_runtime::dds::DdsSecurity { keystore: keystore.into(), enclave: Some(enclave.into()) }),
        ..abot_runtime::DdsConfig::loopback()
    };
    abot_runtime::dds::create_context(&config, domain, enclave).expect("secure DDS context on loopback")
}
