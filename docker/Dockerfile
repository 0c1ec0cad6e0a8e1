# ABot-C0 runtime for the robot: builds abot_msgs as a ROS 2 interface package (so ROS 2 tools such
# as `ros2 topic echo` understand our topics) and the Rust workspace, on a ROS 2 Jazzy base.
# Not built in CI (no Docker engine runs there). Build from the repository root:
#   docker build -f docker/Dockerfile -t abot-c0 .
FROM ros:jazzy-ros-base

RUN apt-get update && apt-get install -y --no-install-recommends \
        curl build-essential pkg-config libssl-dev python3-venv python3-pip \
    && rm -rf /var/lib/apt/lists/*
RUN curl --proto '=https' --tlsv1.2 -sSf https://sh.rustup.rs | sh -s -- -y --profile minimal
ENV PATH=/root/.cargo/bin:$PATH

WORKDIR /opt/abot
COPY . .

# The ROS 2 interface package from the same .msg files the Rust and Python types are built from.
RUN . /opt/ros/jazzy/setup.sh \
    && mkdir -p /opt/abot_ws/src && cp -r msgs/abot_msgs /opt/abot_ws/src/ \
    && cd /opt/abot_ws && colcon build --packages-select abot_msgs

RUN tools/patch-crates.sh && cargo build --release --locked && cp target/release/abot /usr/local/bin/abot

# On the robot, launch a robot config that names the robot's own network interfaces (dds.networks);
# the shipped sim configs stay on loopback.
CMD ["bash", "-c", ". /opt/ros/jazzy/setup.sh && . /opt/abot_ws/install/setup.sh && abot launch launch_configs/ping_echo.yaml"]
