//! `rt-mcap` — inspect a recording (finished or not).
//!
//! ```text
//! rt-mcap info FILE             → one JSON object: topics (schema, count), metadata names, finished
//! rt-mcap metadata FILE         → one JSON object: every metadata record
//! rt-mcap base-pose FILE        → per line: sim_time_s x y z qx qy qz qw (f64 as {:.17e})
//! rt-mcap topic FILE TOPIC      → one JSON object per message (JointStates, Log, PoseInFrame, FrameTransforms;
//!                                 SceneUpdate with its meshes as point and triangle counts;
//!                                 RawImage as size, encoding, step, FNV-1a checksum, pixel mean/std)
//! ```

use rt_recorder::reader;
use std::io::Write;

fn usage() -> ! {
    eprintln!("usage: rt-mcap info FILE | rt-mcap metadata FILE | rt-mcap base-pose FILE | rt-mcap topic FILE TOPIC");
    std::process::exit(2);
}

fn read(path: &str) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| {
        eprintln!("rt-mcap: cannot read {path}: {e}");
        std::process::exit(1);
    })
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out = std::io::stdout();
    let mut out = std::io::BufWriter::new(out.lock());
    let res: anyhow::Result<()> = (|| {
        match args.iter().map(String::as_str).collect::<Vec<_>>().as_slice() {
            ["info", f] => {
                let info = reader::info(&read(f));
                if let Some(t) = &info.truncated {
                    eprintln!("rt-mcap: {f} is unfinished; read up to the cut ({t})");
                }
                writeln!(out, "{}", serde_json::to_string(&info)?)?;
            }
            ["metadata", f] => writeln!(out, "{}", serde_json::to_string(&reader::metadata(&read(f)))?)?,
            ["base-pose", f] => {
                for p in reader::base_poses(&read(f))? {
                    writeln!(out, "{}", reader::base_pose_line(&p))?;
                }
            }
            ["topic", f, topic] => {
                for v in reader::topic_json(&read(f), topic)? {
                    writeln!(out, "{v}")?;
                }
            }
            _ => usage(),
        }
        Ok(())
    })();
    if let Err(e) = res.and_then(|_| out.flush().map_err(Into::into)) {
        if e.downcast_ref::<std::io::Error>().is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe) {
            return; // `| head`
        }
        eprintln!("rt-mcap: {e:#}");
        std::process::exit(1);
    }
}
