//! The service's [`Producer`] for the pipeline's producer runtime ([`kinefuse_pipeline::producer`]): the
//! frames of a [`FrameSource`] on `<prefix>/mocap`, one [`MarkerFrameHeader`] + `[Marker]` slice each,
//! `sequence` consecutive from 0. Waiting, pacing, stop requests, END_OF_STREAM and linger are the
//! runtime's.

use iceoryx2::port::publisher::Publisher;
use kinefuse_msgs::{Marker, MarkerFrameHeader, SCHEMA_VERSION, monotonic_ns, topic};
use kinefuse_pipeline::bus::{Bus, Ipc};
use kinefuse_pipeline::producer::{Producer, Step, Stream, Tally};

use crate::{Error, Frame, FrameSource, Next};

/// The frame source being published, and what its frames held.
pub(crate) struct Mocap<'a> {
    source: &'a mut dyn FrameSource,
    wait_for: usize,
    /// Markers per frame (the largest, at least the source's [`FrameSource::max_markers`]).
    pub(crate) markers: usize,
    /// Marker observations published with `valid = 0`.
    pub(crate) occluded: u64,
}

impl<'a> Mocap<'a> {
    pub(crate) fn new(source: &'a mut dyn FrameSource, wait_for: usize) -> Self {
        let markers = source.max_markers();
        Self { source, wait_for, markers, occluded: 0 }
    }
}

/// The slice publisher, and the service name its errors give.
pub(crate) struct Ports {
    frames: Publisher<Ipc, [Marker], MarkerFrameHeader>,
    service: String,
}

impl Producer for Mocap<'_> {
    type Item = Frame;
    type Ports = Ports;

    fn streams(&self) -> Vec<Stream> {
        vec![Stream { topic: topic::MOCAP, wait_for: self.wait_for, unit: "frame" }]
    }

    fn describe(&self) -> String {
        self.source.describe()
    }

    fn is_replay(&self) -> bool {
        self.source.is_replay()
    }

    fn open(&mut self, bus: &Bus) -> Result<Ports, Error> {
        let frames = bus.slice_publisher::<Marker, MarkerFrameHeader>(topic::MOCAP, self.source.max_markers())?;
        Ok(Ports { frames, service: topic::service_name(bus.prefix(), topic::MOCAP) })
    }

    fn subscribers(&self, bus: &Bus, _stream: usize) -> usize {
        bus.slice_subscriber_count::<Marker, MarkerFrameHeader>(topic::MOCAP)
    }

    fn next(&mut self, frame: &mut Frame) -> Result<Step, Error> {
        Ok(match self.source.next_frame(frame)? {
            Next::End => Step::End,
            Next::Pending => Step::Wait,
            Next::Frame => Step::Item { stream: 0, time_s: frame.time_s },
        })
    }

    fn publish(&mut self, ports: &Ports, frame: &Frame, _stream: usize, tally: &mut Tally) -> Result<(), Error> {
        let service = &ports.service;
        let header = MarkerFrameHeader {
            schema_version: SCHEMA_VERSION,
            n_markers: u32::try_from(frame.markers.len()).unwrap_or(u32::MAX),
            sequence: tally.sequence(),
            frame_number: frame.frame_number,
            time_s: frame.time_s,
            host_receive_ns: frame.host_receive_ns.unwrap_or_else(monotonic_ns),
        };
        let mut loaned = ports
            .frames
            .loan_slice_uninit(frame.markers.len())
            .map_err(|e| Error::Ipc(format!("loan on {service}: {e:?}")))?;
        *loaned.user_header_mut() = header;
        let reached = loaned
            .write_from_slice(&frame.markers)
            .send()
            .map_err(|e| Error::Ipc(format!("send on {service}: {e:?}")))?;
        tally.sent(reached);
        self.markers = self.markers.max(frame.markers.len());
        self.occluded += frame.markers.iter().filter(|m| m.valid == 0).count() as u64;
        Ok(())
    }
}
