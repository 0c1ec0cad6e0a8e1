//! The graph's shared-memory channels (`msgs/shm.yaml`, [`abot_msgs::shm`]) over iceoryx2: data
//! too big for DDS, above all LiDAR scans. Each channel's service is named after the DDS domain
//! (`abot/domain<N>/<name>`), so graphs on different domains never meet. The element and header
//! layouts here are the ones `abot_msgs_py.shm` declares in ctypes for the Python side; iceoryx2
//! checks type name, size and alignment when a port opens, and refuses a mismatch.

use abot_msgs::ShmChannel;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use crate::RuntimeError;

/// One LiDAR return, m, in the frame the scan's header names.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("abot::LidarPoint")]
#[repr(C)]
pub struct LidarPoint {
    pub x: f32,
    pub y: f32,
    pub z: f32,
}

impl LidarPoint {
    /// The points as (x, y, z) arrays, in place (no copy: shared memory is read where it lies).
    pub fn as_xyz(points: &[LidarPoint]) -> &[[f32; 3]] {
        const _: () = assert!(std::mem::size_of::<LidarPoint>() == std::mem::size_of::<[f32; 3]>());
        const _: () = assert!(std::mem::align_of::<LidarPoint>() == std::mem::align_of::<[f32; 3]>());
        // SAFETY: LidarPoint is #[repr(C)] of exactly three f32 (no padding: same size and
        // alignment as [f32; 3], asserted above), so a slice of one is a valid slice of the other.
        unsafe { std::slice::from_raw_parts(points.as_ptr().cast::<[f32; 3]>(), points.len()) }
    }
}

/// A scan's header: capture time (the sensor's clock, ns), sequence number, and the URDF link
/// whose frame the points are in (NUL-padded).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("abot::ScanHeader")]
#[repr(C)]
pub struct ScanHeader {
    pub stamp_ns: i64,
    pub seq: u64,
    pub frame: [u8; 32],
}

impl ScanHeader {
    pub fn new(stamp_ns: i64, seq: u64, frame: &str) -> ScanHeader {
        let mut out = ScanHeader { stamp_ns, seq, frame: [0; 32] };
        let n = frame.len().min(32);
        out.frame[..n].copy_from_slice(&frame.as_bytes()[..n]);
        out
    }

    /// The frame name (up to the first NUL); `?` for one that is not UTF-8.
    pub fn frame(&self) -> &str {
        let end = self.frame.iter().position(|&b| b == 0).unwrap_or(32);
        std::str::from_utf8(&self.frame[..end]).unwrap_or("?")
    }
}

fn shm_error(what: &str, service: &str, e: impl std::fmt::Debug) -> RuntimeError {
    RuntimeError::Config(format!("iceoryx2 service `{service}`: {what}: {e:?}"))
}

fn node(name: &str) -> Result<Node<ipc::Service>, RuntimeError> {
    set_log_level_from_env_or(LogLevel::Error);
    let node_name = NodeName::new(name).map_err(|e| shm_error("node name", name, e))?;
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| shm_error("node", name, e))
}

type Factory<E, H> = PubSubFactory<ipc::Service, [E], H>;
type OpenPort<E, H> = (Factory<E, H>, Subscriber<ipc::Service, [E], H>);

/// The receiving end of a channel. The service may not exist yet (its publisher not started):
/// `poll` keeps trying to open it, and says whether it is there.
pub struct ShmSubscriber<
    E: ZeroCopySend + std::fmt::Debug + 'static,
    H: ZeroCopySend + std::fmt::Debug + Default + 'static,
> {
    service: String,
    node: Node<ipc::Service>,
    port: Option<OpenPort<E, H>>,
    /// Why the last open failed (`DoesNotExist` until the publisher creates the service).
    pub last_error: Option<String>,
}

/// What a poll found: the samples, each handed to the callback while it is still in shared memory.
impl<E: ZeroCopySend + std::fmt::Debug + 'static, H: ZeroCopySend + std::fmt::Debug + Default + 'static>
    ShmSubscriber<E, H>
{
    pub fn new(channel: &ShmChannel, domain: u16, node_name: &str) -> Result<Self, RuntimeError> {
        Ok(ShmSubscriber { service: channel.service(domain), node: node(node_name)?, port: None, last_error: None })
    }

    pub fn service(&self) -> &str {
        &self.service
    }

    fn open(&mut self) -> bool {
        if self.port.is_some() {
            return true;
        }
        let name = match ServiceName::new(&self.service) {
            Ok(n) => n,
            Err(e) => {
                self.last_error = Some(format!("{e:?}"));
                return false;
            }
        };
        let opened = self.node.service_builder(&name).publish_subscribe::<[E]>().user_header::<H>().open();
        match opened {
            Ok(factory) => match factory.subscriber_builder().create() {
                Ok(sub) => {
                    self.port = Some((factory, sub));
                    self.last_error = None;
                    true
                }
                Err(e) => {
                    self.last_error = Some(format!("subscriber: {e:?}"));
                    false
                }
            },
            Err(e) => {
                self.last_error = Some(format!("{e:?}"));
                false
            }
        }
    }

    /// The service exists and has at least one publisher.
    pub fn connected(&self) -> bool {
        self.port.as_ref().is_some_and(|(f, _)| f.dynamic_config().number_of_publishers() > 0)
    }

    /// Opens the service if needed, then hands every waiting sample to `each` (header, elements).
    /// Returns how many samples there were; errors name the service.
    pub fn poll(&mut self, mut each: impl FnMut(&H, &[E])) -> Result<usize, RuntimeError> {
        if !self.open() {
            return Ok(0);
        }
        let (_, sub) = self.port.as_ref().expect("opened");
        let mut n = 0;
        loop {
            match sub.receive() {
                Ok(Some(sample)) => {
                    each(sample.user_header(), sample.payload());
                    n += 1;
                }
                Ok(None) => return Ok(n),
                Err(e) => return Err(shm_error("receive", &self.service, e)),
            }
        }
    }
}

/// The sending end of a channel: creates the service (or opens it), and copies each message
/// straight into a loaned shared-memory sample (the segment grows for a bigger one).
pub struct ShmPublisher<
    E: ZeroCopySend + std::fmt::Debug + Copy + 'static,
    H: ZeroCopySend + std::fmt::Debug + Default + 'static,
> {
    service: String,
    _node: Node<ipc::Service>,
    _factory: Factory<E, H>,
    publisher: Publisher<ipc::Service, [E], H>,
}

impl<
        E: ZeroCopySend + std::fmt::Debug + Copy + 'static,
        H: ZeroCopySend + std::fmt::Debug + Default + Copy + 'static,
    > ShmPublisher<E, H>
{
    pub fn new(channel: &ShmChannel, domain: u16, node_name: &str, max_len: usize) -> Result<Self, RuntimeError> {
        let service = channel.service(domain);
        let node = node(node_name)?;
        let name = ServiceName::new(&service).map_err(|e| shm_error("name", &service, e))?;
        let factory = node
            .service_builder(&name)
            .publish_subscribe::<[E]>()
            .user_header::<H>()
            .open_or_create()
            .map_err(|e| shm_error("open or create", &service, e))?;
        let publisher = factory
            .publisher_builder()
            .initial_max_slice_len(max_len)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| shm_error("publisher", &service, e))?;
        Ok(ShmPublisher { service, _node: node, _factory: factory, publisher })
    }

    pub fn service(&self) -> &str {
        &self.service
    }

    pub fn send(&self, header: H, elements: &[E]) -> Result<(), RuntimeError> {
        let mut sample =
            self.publisher.loan_slice_uninit(elements.len()).map_err(|e| shm_error("loan", &self.service, e))?;
        *sample.user_header_mut() = header;
        let sample = sample.write_from_slice(elements);
        sample.send().map_err(|e| shm_error("send", &self.service, e))?;
        Ok(())
    }
}

/// The LiDAR scan channel's ends.
pub type ScanSubscriber = ShmSubscriber<LidarPoint, ScanHeader>;
pub type ScanPublisher = ShmPublisher<LidarPoint, ScanHeader>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_names_are_the_declared_ones() {
        let lidar = abot_msgs::shm::LIDAR_SCAN;
        assert_eq!(unsafe { LidarPoint::type_name() }, lidar.element);
        assert_eq!(unsafe { ScanHeader::type_name() }, lidar.header);
        assert_eq!(std::mem::size_of::<LidarPoint>(), 12);
        assert_eq!(std::mem::size_of::<ScanHeader>(), 48);
    }

    #[test]
    fn a_scan_goes_through_and_a_missing_service_is_named() {
        let lidar = abot_msgs::shm::LIDAR_SCAN;
        // A domain no test graph uses; the service is this process's own.
        let domain = 231;
        let mut sub = ScanSubscriber::new(&lidar, domain, "shm_test_sub").unwrap();
        assert_eq!(sub.poll(|_, _| ()).unwrap(), 0);
        assert!(!sub.connected());
        assert!(sub.last_error.as_deref().is_some_and(|e| e.contains("DoesNotExist")), "{:?}", sub.last_error);
        let publisher = ScanPublisher::new(&lidar, domain, "shm_test_pub", 1000).unwrap();
        let points: Vec<LidarPoint> = (0..5000).map(|i| LidarPoint { x: i as f32, y: 1.0, z: -1.0 }).collect();
        assert_eq!(sub.poll(|_, _| ()).unwrap(), 0, "opened now, nothing sent yet");
        assert!(sub.connected());
        publisher.send(ScanHeader::new(42, 7, "lidar"), &points).unwrap();
        let mut got = Vec::new();
        sub.poll(|h, p| got.push((h.stamp_ns, h.seq, h.frame().to_string(), p.len(), p[4999].x))).unwrap();
        assert_eq!(got, vec![(42, 7, "lidar".to_string(), 5000, 4999.0)]);
    }
}
