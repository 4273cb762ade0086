//! Reading recordings back (the `rt-mcap` tool and the tests). Everything here streams the file
//! from its start, so a file that was flushed but never finished (kill -9: no summary section, maybe
//! a torn record at the end) still yields every message before the cut; the cut is reported, not
//! an error.

use foxglove::messages::{FrameTransforms, JointStates, Log, PoseInFrame, RawImage, SceneUpdate, Timestamp};
use foxglove::Decode;
use mcap::read::{LinearReader, MessageStream, Options};
use mcap::records::Record;
use serde_json::{json, Value};
use std::collections::BTreeMap;

/// One message, decoded only as far as its channel.
#[derive(Debug, Clone)]
pub struct RawMsg {
    /// Topic.
    pub topic: String,
    /// Schema name (`foxglove.JointStates` ...), empty when none.
    pub schema: String,
    /// MCAP log time, ns (wall time).
    pub log_time: u64,
    /// Serialized message.
    pub data: Vec<u8>,
}

/// All messages that can be read, and why reading stopped early (a torn tail), if it did.
pub fn messages(buf: &[u8]) -> (Vec<RawMsg>, Option<String>) {
    let mut out = Vec::new();
    let stream = match MessageStream::new_with_options(buf, Options::IgnoreEndMagic.into()) {
        Ok(s) => s,
        Err(e) => return (out, Some(e.to_string())),
    };
    for m in stream {
        match m {
            Ok(m) => out.push(RawMsg {
                topic: m.channel.topic.clone(),
                schema: m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
                log_time: m.log_time,
                data: m.data.into_owned(),
            }),
            Err(e) => return (out, Some(e.to_string())),
        }
    }
    (out, None)
}

/// Metadata records (name → key/values) found by a linear scan.
pub fn metadata(buf: &[u8]) -> BTreeMap<String, BTreeMap<String, String>> {
    let mut out = BTreeMap::new();
    let Ok(reader) = LinearReader::new_with_options(buf, Options::IgnoreEndMagic.into()) else {
        return out;
    };
    for r in reader {
        match r {
            Ok(Record::Metadata(m)) => {
                out.insert(m.name, m.metadata);
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
    out
}

/// True when the file ends with a valid footer and summary (it was finished).
pub fn has_summary(buf: &[u8]) -> bool {
    matches!(mcap::read::Summary::read(buf), Ok(Some(_)))
}

/// Per-topic facts of [`info`].
#[derive(Debug, Clone, serde::Serialize, PartialEq)]
pub struct TopicInfo {
    /// Schema name.
    pub schema: String,
    /// Messages.
    pub messages: u64,
}

/// Summary of a file (what `rt-mcap info` prints).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Info {
    /// File size.
    pub bytes: u64,
    /// Topic → schema and count.
    pub topics: BTreeMap<String, TopicInfo>,
    /// Messages in all.
    pub messages: u64,
    /// Metadata record names.
    pub metadata: Vec<String>,
    /// The file has a summary section (it was finished).
    pub finished: bool,
    /// Why reading stopped before the end, for an unfinished file.
    pub truncated: Option<String>,
    /// First and last log time, ns.
    pub log_time_range: Option<[u64; 2]>,
}

/// [`Info`] of a file's bytes.
pub fn info(buf: &[u8]) -> Info {
    let (msgs, truncated) = messages(buf);
    let mut topics: BTreeMap<String, TopicInfo> = BTreeMap::new();
    let mut range: Option<[u64; 2]> = None;
    for m in &msgs {
        let e = topics.entry(m.topic.clone()).or_insert_with(|| TopicInfo { schema: m.schema.clone(), messages: 0 });
        e.messages += 1;
        range = Some(match range {
            None => [m.log_time, m.log_time],
            Some([a, b]) => [a.min(m.log_time), b.max(m.log_time)],
        });
    }
    let finished = has_summary(buf);
    Info {
        bytes: buf.len() as u64,
        messages: msgs.len() as u64,
        topics,
        metadata: metadata(buf).into_keys().collect(),
        finished,
        truncated: if finished { None } else { truncated },
        log_time_range: range,
    }
}

fn ts_ns(t: &Option<Timestamp>) -> u64 {
    t.map(|t| t.total_nanos()).unwrap_or(0)
}

/// A `/sim/base_pose` sample: sim time, position, quaternion (x, y, z, w as stored).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BasePose {
    /// Sim time, ns (the message's timestamp).
    pub sim_ns: u64,
    /// Position, m.
    pub pos: [f64; 3],
    /// Orientation x, y, z, w.
    pub quat_xyzw: [f64; 4],
}

/// Decodes a `foxglove.PoseInFrame`.
pub fn decode_pose(data: &[u8]) -> anyhow::Result<BasePose> {
    let p = PoseInFrame::decode(data)?;
    let pose = p.pose.unwrap_or_default();
    let v = pose.position.unwrap_or_default();
    let q = pose.orientation.unwrap_or_default();
    Ok(BasePose { sim_ns: ts_ns(&p.timestamp), pos: [v.x, v.y, v.z], quat_xyzw: [q.x, q.y, q.z, q.w] })
}

/// Every `/sim/base_pose` sample of the file, in file order.
pub fn base_poses(buf: &[u8]) -> anyhow::Result<Vec<BasePose>> {
    let (msgs, _) = messages(buf);
    msgs.iter().filter(|m| m.topic == crate::writer::topics::BASE_POSE).map(|m| decode_pose(&m.data)).collect()
}

/// One line of `rt-mcap base-pose`: `sim_time_s x y z qx qy qz qw` with every f64 in `{:.17e}`
/// (round-trips exactly, so two lines are equal iff the values are bitwise equal).
pub fn base_pose_line(p: &BasePose) -> String {
    let mut s = format!("{:.9}", p.sim_ns as f64 / 1e9);
    for v in p.pos.iter().chain(p.quat_xyzw.iter()) {
        s.push_str(&format!(" {v:.17e}"));
    }
    s
}

fn opt(v: Option<f64>) -> Value {
    match v {
        Some(x) if x.is_finite() => json!(x),
        Some(x) => json!(x.to_string()),
        None => Value::Null,
    }
}

/// A message as JSON, by schema name (`foxglove.JointStates`, `foxglove.Log`, `foxglove.PoseInFrame`).
pub fn decode_json(schema: &str, data: &[u8]) -> anyhow::Result<Value> {
    Ok(match schema {
        "foxglove.JointStates" => {
            let m = JointStates::decode(data)?;
            json!({
                "timestamp_ns": ts_ns(&m.timestamp),
                "name": m.joints.iter().map(|j| j.name.clone()).collect::<Vec<_>>(),
                "position": m.joints.iter().map(|j| opt(j.position)).collect::<Vec<_>>(),
                "velocity": m.joints.iter().map(|j| opt(j.velocity)).collect::<Vec<_>>(),
                "effort": m.joints.iter().map(|j| opt(j.effort)).collect::<Vec<_>>(),
            })
        }
        "foxglove.Log" => {
            let m = Log::decode(data)?;
            json!({"timestamp_ns": ts_ns(&m.timestamp), "level": m.level, "name": m.name, "message": m.message})
        }
        "foxglove.PoseInFrame" => {
            let m = PoseInFrame::decode(data)?;
            let p = decode_pose(data)?;
            json!({"timestamp_ns": p.sim_ns, "frame_id": m.frame_id, "position": p.pos, "orientation_xyzw": p.quat_xyzw})
        }
        "foxglove.RawImage" => {
            // The pixels as a checksum (FNV-1a 64) and their spread, not the bytes themselves.
            let m = RawImage::decode(data)?;
            let mut h = 0xcbf29ce484222325u64;
            let (mut sum, mut sum2) = (0f64, 0f64);
            for &b in m.data.iter() {
                h ^= b as u64;
                h = h.wrapping_mul(0x100000001b3);
                sum += b as f64;
                sum2 += (b as f64) * (b as f64);
            }
            let n = m.data.len().max(1) as f64;
            let mean = sum / n;
            json!({"timestamp_ns": ts_ns(&m.timestamp), "frame_id": m.frame_id, "width": m.width, "height": m.height,
                   "encoding": m.encoding, "step": m.step, "data_bytes": m.data.len(), "fnv1a64": format!("{h:016x}"),
                   "pixel_mean": mean, "pixel_std": (sum2 / n - mean * mean).max(0.0).sqrt()})
        }
        "foxglove.SceneUpdate" => {
            let m = SceneUpdate::decode(data)?;
            let ents: Vec<Value> = m
                .entities
                .iter()
                .map(|e| {
                    let meta: serde_json::Map<String, Value> = e.metadata.iter().map(|kv| (kv.key.clone(), json!(kv.value))).collect();
                    let cubes: Vec<Value> = e
                        .cubes
                        .iter()
                        .map(|c| {
                            let p = c.pose.unwrap_or_default();
                            let (pos, q, s) =
                                (p.position.unwrap_or_default(), p.orientation.unwrap_or_default(), c.size.unwrap_or_default());
                            json!({"position": [pos.x, pos.y, pos.z], "quat_wxyz": [q.w, q.x, q.y, q.z], "size": [s.x, s.y, s.z]})
                        })
                        .collect();
                    let spheres: Vec<Value> = e
                        .spheres
                        .iter()
                        .map(|c| {
                            let p = c.pose.unwrap_or_default().position.unwrap_or_default();
                            json!({"position": [p.x, p.y, p.z], "size_m": c.size.unwrap_or_default().x})
                        })
                        .collect();
                    // Meshes: their sizes, not the vertices.
                    let tris: Vec<Value> =
                        e.triangles.iter().map(|t| json!({"points": t.points.len(), "triangles": t.indices.len() / 3})).collect();
                    json!({"id": e.id, "frame_id": e.frame_id, "timestamp_ns": ts_ns(&e.timestamp), "metadata": meta, "cubes": cubes,
                           "spheres": spheres, "cylinders": e.cylinders.len(), "triangle_lists": tris})
                })
                .collect();
            json!({"timestamp_ns": m.entities.first().map_or(0, |e| ts_ns(&e.timestamp)), "entities": ents})
        }
        "foxglove.FrameTransforms" => {
            let m = FrameTransforms::decode(data)?;
            let tfs: Vec<Value> = m
                .transforms
                .iter()
                .map(|t| {
                    let (p, q) = (t.translation.unwrap_or_default(), t.rotation.unwrap_or_default());
                    json!({"timestamp_ns": ts_ns(&t.timestamp), "parent": t.parent_frame_id, "child": t.child_frame_id,
                           "translation": [p.x, p.y, p.z], "rotation_wxyz": [q.w, q.x, q.y, q.z]})
                })
                .collect();
            json!({"timestamp_ns": m.transforms.first().map_or(0, |t| ts_ns(&t.timestamp)), "transforms": tfs})
        }
        other => anyhow::bail!("no JSON decoder for schema '{other}'"),
    })
}

/// Every message of `topic` as JSON (`log_time_ns` added).
pub fn topic_json(buf: &[u8], topic: &str) -> anyhow::Result<Vec<Value>> {
    let (msgs, _) = messages(buf);
    msgs.iter()
        .filter(|m| m.topic == topic)
        .map(|m| {
            let mut v = decode_json(&m.schema, &m.data)?;
            v["log_time_ns"] = json!(m.log_time);
            Ok(v)
        })
        .collect()
}
