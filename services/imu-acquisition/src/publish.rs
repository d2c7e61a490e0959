//! The service's [`Producer`] for the pipeline's producer runtime ([`kinefuse_pipeline::producer`]): the
//! epochs of a [`Source`] on `<prefix>/imu` ([`ImuSample`], one per reading, `sequence` consecutive from 0
//! across all samples) and, merged with them by time, the rows of a [`JointReplay`] on `<prefix>/joints`
//! ([`JointSample`]). Waiting, pacing, stop requests, END_OF_STREAM and linger are the runtime's.

use iceoryx2::port::publisher::Publisher;
use kinefuse_msgs::{ImuSample, JointSample, MAX_JOINTS, Name, SCHEMA_VERSION, monotonic_ns, topic};
use kinefuse_pipeline::bus::{Bus, Ipc};
use kinefuse_pipeline::producer::{Producer, Step, Stream, Tally};

use crate::{Epoch, Error, JointReplay, Next, Source};

/// Index of `imu` in [`Imu::streams`].
const IMU: usize = 0;
/// Index of `joints` in [`Imu::streams`].
const JOINTS: usize = 1;

/// The IMU source and the joint replay being published.
pub(crate) struct Imu<'a> {
    source: &'a mut dyn Source,
    joints: Option<&'a mut JointReplay>,
    imu_wait: usize,
    joint_wait: usize,
    /// The buffer's epoch is read but not published yet (a joint row went first).
    have_epoch: bool,
    imu_done: bool,
}

impl<'a> Imu<'a> {
    pub(crate) fn new(
        source: &'a mut dyn Source,
        joints: Option<&'a mut JointReplay>,
        imu_wait: usize,
        joint_wait: usize,
    ) -> Self {
        Self { source, joints, imu_wait, joint_wait, have_epoch: false, imu_done: false }
    }
}

/// The runtime's buffer: the next epoch and the last joint row read.
pub(crate) struct Item {
    epoch: Epoch,
    joint_time_s: f64,
    values: [f64; MAX_JOINTS],
}

impl Default for Item {
    fn default() -> Self {
        Self { epoch: Epoch::default(), joint_time_s: f64::NAN, values: [f64::NAN; MAX_JOINTS] }
    }
}

/// The publishers, and the service names their errors give.
pub(crate) struct Ports {
    imu: Publisher<Ipc, ImuSample, ()>,
    joints: Option<Publisher<Ipc, JointSample, ()>>,
    imu_service: String,
    joint_service: String,
}

impl Producer for Imu<'_> {
    type Item = Item;
    type Ports = Ports;

    fn streams(&self) -> Vec<Stream> {
        let mut s = vec![Stream { topic: topic::IMU, wait_for: self.imu_wait, unit: "sample" }];
        if self.joints.is_some() {
            s.push(Stream { topic: topic::JOINTS, wait_for: self.joint_wait, unit: "joint row" });
        }
        s
    }

    fn describe(&self) -> String {
        self.source.describe()
    }

    fn is_replay(&self) -> bool {
        self.source.is_replay()
    }

    fn open(&mut self, bus: &Bus) -> Result<Ports, Error> {
        let imu = bus.publisher::<ImuSample>(topic::IMU)?;
        let joints = match self.joints {
            Some(_) => Some(bus.publisher::<JointSample>(topic::JOINTS)?),
            None => None,
        };
        Ok(Ports {
            imu,
            joints,
            imu_service: topic::service_name(bus.prefix(), topic::IMU),
            joint_service: topic::service_name(bus.prefix(), topic::JOINTS),
        })
    }

    fn subscribers(&self, bus: &Bus, stream: usize) -> usize {
        match stream {
            IMU => bus.subscriber_count::<ImuSample>(topic::IMU),
            _ => bus.subscriber_count::<JointSample>(topic::JOINTS),
        }
    }

    fn next(&mut self, item: &mut Item) -> Result<Step, Error> {
        if !self.have_epoch && !self.imu_done {
            match self.source.next_epoch(&mut item.epoch)? {
                Next::End => self.imu_done = true,
                Next::Pending => return Ok(Step::Wait),
                Next::Epoch => self.have_epoch = true,
            }
        }
        // A joint row goes first unless the pending epoch is earlier (NaN times go at once).
        if let Some(j) = self.joints.as_deref_mut()
            && let Some(tj) = j.peek_time()
            && (!self.have_epoch || !(tj > item.epoch.time_s))
        {
            j.next_row(&mut item.values);
            item.joint_time_s = tj;
            return Ok(Step::Item { stream: JOINTS, time_s: tj });
        }
        if !self.have_epoch {
            return Ok(Step::End);
        }
        self.have_epoch = false;
        Ok(Step::Item { stream: IMU, time_s: item.epoch.replay_time_s.unwrap_or(item.epoch.time_s) })
    }

    fn publish(&mut self, ports: &Ports, item: &Item, stream: usize, tally: &mut Tally) -> Result<(), Error> {
        if stream == JOINTS {
            return self.publish_joints(ports, item, tally);
        }
        let epoch = &item.epoch;
        let service = &ports.imu_service;
        for r in &epoch.readings {
            let sample = ImuSample {
                schema_version: SCHEMA_VERSION,
                status: r.status,
                sequence: tally.sequence(),
                epoch: epoch.index,
                time_s: epoch.time_s,
                device_time_ns: epoch.device_time_ns,
                host_receive_ns: epoch.host_receive_ns.unwrap_or_else(monotonic_ns),
                sensor: r.sensor,
                gyro_radps: r.gyro_radps,
                specific_force_mps2: r.specific_force_mps2,
            };
            let loaned = ports.imu.loan_uninit().map_err(|e| Error::Ipc(format!("loan on {service}: {e:?}")))?;
            let reached =
                loaned.write_payload(sample).send().map_err(|e| Error::Ipc(format!("send on {service}: {e:?}")))?;
            tally.sent(reached);
        }
        Ok(())
    }

    fn summary(&self) -> Option<String> {
        self.source.summary()
    }
}

impl Imu<'_> {
    fn publish_joints(&self, ports: &Ports, item: &Item, tally: &mut Tally) -> Result<(), Error> {
        let (Some(replay), Some(publisher)) = (self.joints.as_deref(), &ports.joints) else { return Ok(()) };
        let names = replay.names();
        let mut m = JointSample {
            schema_version: SCHEMA_VERSION,
            n: names.len() as u32,
            sequence: tally.sequence(),
            time_s: item.joint_time_s,
            host_receive_ns: monotonic_ns(),
            names: [Name::EMPTY; MAX_JOINTS],
            values: item.values,
        };
        m.names[..names.len()].copy_from_slice(names);
        let reached =
            publisher.send_copy(m).map_err(|e| Error::Ipc(format!("send on {}: {e:?}", ports.joint_service)))?;
        tally.sent(reached);
        Ok(())
    }
}
