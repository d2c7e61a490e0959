//! JSON form of the pipeline payloads, as written into the MCAP log (message encoding `json`) and described
//! by the JSON Schemas of [`schema`] (schema encoding `jsonschema`).
//!
//! Field names are the Rust field names of [`kinefuse_msgs`]. Differences from the in-memory layout:
//! * [`kinefuse_msgs::Name`]s are strings;
//! * the fixed-capacity joint arrays hold only the entries in use (`n` of [`JointSample`], `n_joints` of
//!   [`StateEstimate`]);
//! * a marker frame is its header's fields plus `markers`, the slice of [`Marker`]s;
//! * non-finite numbers (`NaN` = missing) are written as `null` and read back as `NaN`.
//!
//! Numbers are written in the shortest form that reads back to the identical `f64`, so a decoded message
//! equals the published one.

use kinefuse_msgs::{
    ImuSample, JointSample, MAX_JOINTS, Marker, MarkerFrameHeader, Name, SCHEMA_VERSION, StateEstimate, StreamEvent,
};
use serde::{Deserialize, Deserializer, Serialize};

/// A JSON message that does not fit the payload type (a name too long, too many joints).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct DecodeError(String);

fn name(s: &str) -> Result<Name, DecodeError> {
    Name::new(s).ok_or_else(|| DecodeError(format!("name '{s}' is longer than {} bytes", kinefuse_msgs::NAME_LEN)))
}

fn nan_f64<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

fn nan_vec3<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 3], D::Error> {
    let v = <[Option<f64>; 3]>::deserialize(d)?;
    Ok(v.map(|x| x.unwrap_or(f64::NAN)))
}

fn nan_vec<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    let v = Vec::<Option<f64>>::deserialize(d)?;
    Ok(v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
}

fn joint_array(v: &[f64], what: &str) -> Result<[f64; MAX_JOINTS], DecodeError> {
    if v.len() > MAX_JOINTS {
        return Err(DecodeError(format!("{what}: {} entries, at most {MAX_JOINTS}", v.len())));
    }
    let mut a = [f64::NAN; MAX_JOINTS];
    a[..v.len()].copy_from_slice(v);
    Ok(a)
}

/// [`ImuSample`] as JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuSampleJson {
    /// Payload layout version.
    pub schema_version: u32,
    /// `imu_status` bits.
    pub status: u32,
    /// Consecutive number per publisher.
    pub sequence: u64,
    /// Source row / device counter.
    pub epoch: u64,
    /// Common time base, s.
    #[serde(deserialize_with = "nan_f64")]
    pub time_s: f64,
    /// Sensor clock, ns.
    pub device_time_ns: i64,
    /// Host monotonic clock at reception, ns.
    pub host_receive_ns: i64,
    /// Sensor name.
    pub sensor: String,
    /// Angular velocity, rad/s.
    #[serde(deserialize_with = "nan_vec3")]
    pub gyro_radps: [f64; 3],
    /// Specific force, m/s².
    #[serde(deserialize_with = "nan_vec3")]
    pub specific_force_mps2: [f64; 3],
}

impl From<&ImuSample> for ImuSampleJson {
    fn from(s: &ImuSample) -> Self {
        Self {
            schema_version: s.schema_version,
            status: s.status,
            sequence: s.sequence,
            epoch: s.epoch,
            time_s: s.time_s,
            device_time_ns: s.device_time_ns,
            host_receive_ns: s.host_receive_ns,
            sensor: s.sensor.as_str().to_string(),
            gyro_radps: s.gyro_radps,
            specific_force_mps2: s.specific_force_mps2,
        }
    }
}

impl ImuSampleJson {
    /// Back to the payload.
    pub fn to_msg(&self) -> Result<ImuSample, DecodeError> {
        Ok(ImuSample {
            schema_version: self.schema_version,
            status: self.status,
            sequence: self.sequence,
            epoch: self.epoch,
            time_s: self.time_s,
            device_time_ns: self.device_time_ns,
            host_receive_ns: self.host_receive_ns,
            sensor: name(&self.sensor)?,
            gyro_radps: self.gyro_radps,
            specific_force_mps2: self.specific_force_mps2,
        })
    }
}

/// [`Marker`] as JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerJson {
    /// Label.
    pub name: String,
    /// Position, m (`null` when occluded).
    #[serde(deserialize_with = "nan_vec3")]
    pub position_m: [f64; 3],
    /// 1 = seen.
    pub valid: u32,
    /// Padding.
    pub reserved: u32,
}

/// A marker frame ([`MarkerFrameHeader`] + its [`Marker`] slice) as JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerFrameJson {
    /// Payload layout version.
    pub schema_version: u32,
    /// Number of markers (as the header says).
    pub n_markers: u32,
    /// Consecutive number per publisher.
    pub sequence: u64,
    /// Mocap frame number.
    pub frame_number: u64,
    /// Common time base, s.
    #[serde(deserialize_with = "nan_f64")]
    pub time_s: f64,
    /// Host monotonic clock at reception, ns.
    pub host_receive_ns: i64,
    /// The markers of the frame (the slice, whatever `n_markers` says).
    pub markers: Vec<MarkerJson>,
}

impl MarkerFrameJson {
    /// From a received frame.
    #[must_use]
    pub fn new(h: &MarkerFrameHeader, markers: &[Marker]) -> Self {
        Self {
            schema_version: h.schema_version,
            n_markers: h.n_markers,
            sequence: h.sequence,
            frame_number: h.frame_number,
            time_s: h.time_s,
            host_receive_ns: h.host_receive_ns,
            markers: markers
                .iter()
                .map(|m| MarkerJson {
                    name: m.name.as_str().to_string(),
                    position_m: m.position_m,
                    valid: m.valid,
                    reserved: m.reserved,
                })
                .collect(),
        }
    }

    /// Back to the header and the markers.
    pub fn to_msg(&self) -> Result<(MarkerFrameHeader, Vec<Marker>), DecodeError> {
        let header = MarkerFrameHeader {
            schema_version: self.schema_version,
            n_markers: self.n_markers,
            sequence: self.sequence,
            frame_number: self.frame_number,
            time_s: self.time_s,
            host_receive_ns: self.host_receive_ns,
        };
        let markers = self
            .markers
            .iter()
            .map(|m| {
                Ok(Marker { name: name(&m.name)?, position_m: m.position_m, valid: m.valid, reserved: m.reserved })
            })
            .collect::<Result<Vec<_>, DecodeError>>()?;
        Ok((header, markers))
    }
}

/// [`JointSample`] as JSON (the `n` entries in use).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointSampleJson {
    /// Payload layout version.
    pub schema_version: u32,
    /// Entries in use.
    pub n: u32,
    /// Consecutive number per publisher.
    pub sequence: u64,
    /// Common time base, s.
    #[serde(deserialize_with = "nan_f64")]
    pub time_s: f64,
    /// Host monotonic clock at reception, ns.
    pub host_receive_ns: i64,
    /// Column names.
    pub names: Vec<String>,
    /// Values (rad, m, N m or N).
    #[serde(deserialize_with = "nan_vec")]
    pub values: Vec<f64>,
}

impl From<&JointSample> for JointSampleJson {
    fn from(s: &JointSample) -> Self {
        let n = (s.n as usize).min(MAX_JOINTS);
        Self {
            schema_version: s.schema_version,
            n: s.n,
            sequence: s.sequence,
            time_s: s.time_s,
            host_receive_ns: s.host_receive_ns,
            names: s.names[..n].iter().map(|x| x.as_str().to_string()).collect(),
            values: s.values[..n].to_vec(),
        }
    }
}

impl JointSampleJson {
    /// Back to the payload (unused entries: empty names, `NaN`).
    pub fn to_msg(&self) -> Result<JointSample, DecodeError> {
        if self.names.len() > MAX_JOINTS {
            return Err(DecodeError(format!("names: {} entries, at most {MAX_JOINTS}", self.names.len())));
        }
        let mut names = [Name::EMPTY; MAX_JOINTS];
        for (slot, s) in names.iter_mut().zip(&self.names) {
            *slot = name(s)?;
        }
        Ok(JointSample {
            schema_version: self.schema_version,
            n: self.n,
            sequence: self.sequence,
            time_s: self.time_s,
            host_receive_ns: self.host_receive_ns,
            names,
            values: joint_array(&self.values, "values")?,
        })
    }
}

/// [`StateEstimate`] as JSON (the `n_joints` entries in use).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateEstimateJson {
    /// Payload layout version.
    pub schema_version: u32,
    /// `estimate_status` bits.
    pub status: u32,
    /// Consecutive number (one per filter step).
    pub sequence: u64,
    /// Time of the estimate, s.
    #[serde(deserialize_with = "nan_f64")]
    pub time_s: f64,
    /// Host receive time of the newest input, ns.
    pub input_host_receive_ns: i64,
    /// Host time at publication, ns.
    pub host_publish_ns: i64,
    /// Wall time of the filter step, ns.
    pub compute_ns: i64,
    /// Number of joints.
    pub n_joints: u32,
    /// Measurement rows used.
    pub rows: u32,
    /// Normalised innovation squared.
    #[serde(deserialize_with = "nan_f64")]
    pub nis: f64,
    /// Joint angles, rad.
    #[serde(deserialize_with = "nan_vec")]
    pub q_rad: Vec<f64>,
    /// Joint speeds, rad/s.
    #[serde(deserialize_with = "nan_vec")]
    pub qd_radps: Vec<f64>,
    /// Joint torques, N m.
    #[serde(deserialize_with = "nan_vec")]
    pub tau_nm: Vec<f64>,
    /// Standard deviations of q, rad.
    #[serde(deserialize_with = "nan_vec")]
    pub sd_q_rad: Vec<f64>,
    /// Standard deviations of q̇, rad/s.
    #[serde(deserialize_with = "nan_vec")]
    pub sd_qd_radps: Vec<f64>,
    /// Standard deviations of τ, N m.
    #[serde(deserialize_with = "nan_vec")]
    pub sd_tau_nm: Vec<f64>,
}

impl From<&StateEstimate> for StateEstimateJson {
    fn from(e: &StateEstimate) -> Self {
        let n = (e.n_joints as usize).min(MAX_JOINTS);
        Self {
            schema_version: e.schema_version,
            status: e.status,
            sequence: e.sequence,
            time_s: e.time_s,
            input_host_receive_ns: e.input_host_receive_ns,
            host_publish_ns: e.host_publish_ns,
            compute_ns: e.compute_ns,
            n_joints: e.n_joints,
            rows: e.rows,
            nis: e.nis,
            q_rad: e.q_rad[..n].to_vec(),
            qd_radps: e.qd_radps[..n].to_vec(),
            tau_nm: e.tau_nm[..n].to_vec(),
            sd_q_rad: e.sd_q_rad[..n].to_vec(),
            sd_qd_radps: e.sd_qd_radps[..n].to_vec(),
            sd_tau_nm: e.sd_tau_nm[..n].to_vec(),
        }
    }
}

impl StateEstimateJson {
    /// Back to the payload (unused entries `NaN`).
    pub fn to_msg(&self) -> Result<StateEstimate, DecodeError> {
        Ok(StateEstimate {
            schema_version: self.schema_version,
            status: self.status,
            sequence: self.sequence,
            time_s: self.time_s,
            input_host_receive_ns: self.input_host_receive_ns,
            host_publish_ns: self.host_publish_ns,
            compute_ns: self.compute_ns,
            n_joints: self.n_joints,
            rows: self.rows,
            nis: self.nis,
            q_rad: joint_array(&self.q_rad, "q_rad")?,
            qd_radps: joint_array(&self.qd_radps, "qd_radps")?,
            tau_nm: joint_array(&self.tau_nm, "tau_nm")?,
            sd_q_rad: joint_array(&self.sd_q_rad, "sd_q_rad")?,
            sd_qd_radps: joint_array(&self.sd_qd_radps, "sd_qd_radps")?,
            sd_tau_nm: joint_array(&self.sd_tau_nm, "sd_tau_nm")?,
        })
    }
}

/// [`StreamEvent`] as JSON.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StreamEventJson {
    /// Payload layout version.
    pub schema_version: u32,
    /// `stream_event` kind.
    pub kind: u32,
    /// Stream (topic suffix).
    pub stream: String,
    /// Sequence number of the last sample sent.
    pub last_sequence: u64,
    /// Samples sent in all.
    pub count: u64,
}

impl From<&StreamEvent> for StreamEventJson {
    fn from(e: &StreamEvent) -> Self {
        Self {
            schema_version: e.schema_version,
            kind: e.kind,
            stream: e.stream.as_str().to_string(),
            last_sequence: e.last_sequence,
            count: e.count,
        }
    }
}

impl StreamEventJson {
    /// Back to the payload.
    pub fn to_msg(&self) -> Result<StreamEvent, DecodeError> {
        Ok(StreamEvent {
            schema_version: self.schema_version,
            kind: self.kind,
            stream: name(&self.stream)?,
            last_sequence: self.last_sequence,
            count: self.count,
        })
    }
}

/// JSON Schemas (draft 2020-12) of the messages, one per topic.
pub mod schema {
    use serde_json::{Value, json};

    use super::SCHEMA_VERSION;

    fn u32_() -> Value {
        json!({"type": "integer", "minimum": 0, "maximum": u32::MAX})
    }
    fn u64_(d: &str) -> Value {
        json!({"type": "integer", "minimum": 0, "description": d})
    }
    fn i64_(d: &str) -> Value {
        json!({"type": "integer", "description": d})
    }
    fn num(d: &str) -> Value {
        json!({"type": ["number", "null"], "description": format!("{d} (null = missing)")})
    }
    fn vec3(d: &str) -> Value {
        json!({"type": "array", "items": {"type": ["number", "null"]}, "minItems": 3, "maxItems": 3,
               "description": format!("{d} (null = missing)")})
    }
    fn joints(d: &str) -> Value {
        json!({"type": "array", "items": {"type": ["number", "null"]}, "description": format!("{d}, one per joint in the estimator's joint order")})
    }
    fn string(d: &str) -> Value {
        json!({"type": "string", "description": d})
    }
    fn object(title: &str, description: &str, props: Vec<(&str, Value)>) -> Value {
        let required: Vec<&str> = props.iter().map(|(k, _)| *k).collect();
        let properties: serde_json::Map<String, Value> = props.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
        json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": title,
            "description": description,
            "type": "object",
            "properties": properties,
            "required": required,
            "additionalProperties": false,
        })
    }
    fn version() -> Value {
        json!({"type": "integer", "const": SCHEMA_VERSION, "description": "payload layout version (kinefuse_msgs::SCHEMA_VERSION)"})
    }

    /// `imu`: [`kinefuse_msgs::ImuSample`].
    #[must_use]
    pub fn imu() -> Value {
        object(
            "kinefuse::ImuSample/1",
            "One IMU reading (one sensor, one instant); SI units",
            vec![
                ("schema_version", version()),
                ("status", u32_()),
                ("sequence", u64_("consecutive number per publisher; a gap means samples were lost")),
                ("epoch", u64_("row / device sample counter of the source")),
                ("time_s", num("common time base, s")),
                ("device_time_ns", i64_("sensor clock, ns")),
                ("host_receive_ns", i64_("host CLOCK_MONOTONIC after the read, ns")),
                ("sensor", string("sensor name")),
                ("gyro_radps", vec3("angular velocity in sensor axes, rad/s")),
                ("specific_force_mps2", vec3("specific force in sensor axes, m/s^2")),
            ],
        )
    }

    /// `mocap`: a marker frame ([`kinefuse_msgs::MarkerFrameHeader`] + [`kinefuse_msgs::Marker`]s).
    #[must_use]
    pub fn mocap() -> Value {
        let marker = json!({
            "type": "object",
            "properties": {
                "name": string("marker label"),
                "position_m": vec3("position in the mocap frame, m"),
                "valid": u32_(),
                "reserved": u32_(),
            },
            "required": ["name", "position_m", "valid", "reserved"],
            "additionalProperties": false,
        });
        object(
            "kinefuse::MarkerFrame/1",
            "One mocap frame: the header fields plus the markers; SI units",
            vec![
                ("schema_version", version()),
                ("n_markers", u32_()),
                ("sequence", u64_("consecutive number per publisher")),
                ("frame_number", u64_("frame number of the mocap system")),
                ("time_s", num("common time base, s")),
                ("host_receive_ns", i64_("host CLOCK_MONOTONIC at reception, ns")),
                ("markers", json!({"type": "array", "items": marker})),
            ],
        )
    }

    /// `joints`: [`kinefuse_msgs::JointSample`].
    #[must_use]
    pub fn joints_sample() -> Value {
        object(
            "kinefuse::JointSample/1",
            "Joint sensors at one instant (the n entries in use)",
            vec![
                ("schema_version", version()),
                ("n", u32_()),
                ("sequence", u64_("consecutive number per publisher")),
                ("time_s", num("common time base, s")),
                ("host_receive_ns", i64_("host CLOCK_MONOTONIC at reception, ns")),
                ("names", json!({"type": "array", "items": {"type": "string"}})),
                (
                    "values",
                    json!({"type": "array", "items": {"type": ["number", "null"]}, "description": "rad, m, N m or N (null = missing)"}),
                ),
            ],
        )
    }

    /// `estimate`: [`kinefuse_msgs::StateEstimate`].
    #[must_use]
    pub fn estimate() -> Value {
        object(
            "kinefuse::StateEstimate/1",
            "The estimate after one filter step (the n_joints entries in use)",
            vec![
                ("schema_version", version()),
                ("status", u32_()),
                ("sequence", u64_("consecutive number, one per filter step")),
                ("time_s", num("time of the estimate, s")),
                ("input_host_receive_ns", i64_("host receive time of the newest input, ns")),
                ("host_publish_ns", i64_("host time at publication, ns")),
                ("compute_ns", i64_("wall time of the filter step, ns")),
                ("n_joints", u32_()),
                ("rows", u32_()),
                ("nis", num("normalised innovation squared")),
                ("q_rad", joints("joint angles, rad")),
                ("qd_radps", joints("joint speeds, rad/s")),
                ("tau_nm", joints("joint torques, N m")),
                ("sd_q_rad", joints("standard deviations of q, rad")),
                ("sd_qd_radps", joints("standard deviations of qd, rad/s")),
                ("sd_tau_nm", joints("standard deviations of tau, N m")),
            ],
        )
    }

    /// `events`: [`kinefuse_msgs::StreamEvent`].
    #[must_use]
    pub fn events() -> Value {
        object(
            "kinefuse::StreamEvent/1",
            "A control message of the pipeline (kind 1 = END_OF_STREAM)",
            vec![
                ("schema_version", version()),
                ("kind", u32_()),
                ("stream", string("stream (topic suffix)")),
                ("last_sequence", u64_("sequence number of the last sample sent")),
                ("count", u64_("samples sent in all")),
            ],
        )
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn keys(v: &serde_json::Value) -> Vec<String> {
        let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        k.sort();
        k
    }

    #[test]
    fn nan_is_null_and_back() {
        let mut s = ImuSample {
            schema_version: SCHEMA_VERSION,
            status: 1,
            sequence: 7,
            epoch: 3,
            time_s: 0.1 + 0.2,
            device_time_ns: -5,
            host_receive_ns: 123_456_789_012,
            sensor: Name::new("imu_upper").unwrap(),
            gyro_radps: [f64::NAN, 1e-300, -0.0],
            // Values the default serde_json parser reads back one ULP off (needs `float_roundtrip`).
            specific_force_mps2: [9.810000005000001, 0.9854497299884601, 1.0 / 3.0],
        };
        let text = serde_json::to_string(&ImuSampleJson::from(&s)).unwrap();
        assert!(text.contains("\"gyro_radps\":[null,"), "{text}");
        let back: ImuSampleJson = serde_json::from_str(&text).unwrap();
        let m = back.to_msg().unwrap();
        assert!(m.gyro_radps[0].is_nan());
        s.gyro_radps[0] = 0.0;
        let mut m2 = m;
        m2.gyro_radps[0] = 0.0;
        assert_eq!(m2, s);
        assert_eq!(m2.gyro_radps[2].to_bits(), (-0.0f64).to_bits());
    }

    #[test]
    fn schemas_list_exactly_the_serialized_fields() {
        let imu = ImuSample {
            schema_version: 1,
            status: 0,
            sequence: 0,
            epoch: 0,
            time_s: 0.0,
            device_time_ns: 0,
            host_receive_ns: 0,
            sensor: Name::EMPTY,
            gyro_radps: [0.0; 3],
            specific_force_mps2: [0.0; 3],
        };
        let h = MarkerFrameHeader {
            schema_version: 1,
            n_markers: 1,
            sequence: 0,
            frame_number: 0,
            time_s: 0.0,
            host_receive_ns: 0,
        };
        let mk = Marker { name: Name::EMPTY, position_m: [0.0; 3], valid: 1, reserved: 0 };
        let js = JointSample {
            schema_version: 1,
            n: 1,
            sequence: 0,
            time_s: 0.0,
            host_receive_ns: 0,
            names: [Name::EMPTY; MAX_JOINTS],
            values: [0.0; MAX_JOINTS],
        };
        let ev = StreamEvent { schema_version: 1, kind: 1, stream: Name::EMPTY, last_sequence: 0, count: 0 };
        let cases = [
            (serde_json::to_value(ImuSampleJson::from(&imu)).unwrap(), schema::imu()),
            (serde_json::to_value(MarkerFrameJson::new(&h, &[mk])).unwrap(), schema::mocap()),
            (serde_json::to_value(JointSampleJson::from(&js)).unwrap(), schema::joints_sample()),
            (serde_json::to_value(StateEstimateJson::from(&StateEstimate::empty(2))).unwrap(), schema::estimate()),
            (serde_json::to_value(StreamEventJson::from(&ev)).unwrap(), schema::events()),
        ];
        for (msg, sch) in cases {
            assert_eq!(keys(&msg), keys(&sch["properties"]), "{}", sch["title"]);
            let mut req: Vec<String> =
                sch["required"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect();
            req.sort();
            assert_eq!(keys(&msg), req);
        }
        let marker = &schema::mocap()["properties"]["markers"]["items"];
        let m = serde_json::to_value(MarkerFrameJson::new(&h, &[mk])).unwrap();
        assert_eq!(keys(&m["markers"][0]), keys(&marker["properties"]));
    }

    #[test]
    fn estimate_arrays_hold_n_joints() {
        let mut e = StateEstimate::empty(3);
        e.q_rad[..3].copy_from_slice(&[0.1, 0.2, 0.3]);
        let j = StateEstimateJson::from(&e);
        assert_eq!(j.q_rad, vec![0.1, 0.2, 0.3]);
        assert_eq!(j.sd_tau_nm.len(), 3);
        let back = j.to_msg().unwrap();
        assert_eq!(back.q_rad[..3], e.q_rad[..3]);
        assert!(back.q_rad[3].is_nan());
        let too_many = StateEstimateJson { q_rad: vec![0.0; MAX_JOINTS + 1], ..j };
        assert!(too_many.to_msg().is_err());
    }
}
