//! `rt-render-meshes --src MESH_DIR --out OUT_DIR [--ratio R]`: decimated render meshes for the
//! head cameras (run by `scripts/setup`; idempotent). Prints one JSON line: totals and per file.
fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut src = None;
    let mut out = None;
    let mut ratio = 0.1f64;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut val = || {
            it.next().cloned().unwrap_or_else(|| {
                eprintln!("rt-render-meshes: {a} needs a value");
                std::process::exit(2)
            })
        };
        match a.as_str() {
            "--src" => src = Some(std::path::PathBuf::from(val())),
            "--out" => out = Some(std::path::PathBuf::from(val())),
            "--ratio" => {
                ratio = val().parse().unwrap_or_else(|e| {
                    eprintln!("rt-render-meshes: --ratio: {e}");
                    std::process::exit(2)
                })
            }
            _ => {
                eprintln!("usage: rt-render-meshes --src MESH_DIR --out OUT_DIR [--ratio 0.1]");
                std::process::exit(2)
            }
        }
    }
    let (Some(src), Some(out)) = (src, out) else {
        eprintln!("usage: rt-render-meshes --src MESH_DIR --out OUT_DIR [--ratio 0.1]");
        std::process::exit(2)
    };
    match rt_sim::meshes::decimate_dir(&src, &out, ratio) {
        Ok(r) => {
            let redone = r.files.iter().filter(|f| !f.up_to_date).count();
            eprintln!(
                "rt-render-meshes: {} files ({} decimated now), {} → {} triangles ({:.1} %) in {}",
                r.files.len(),
                redone,
                r.triangles_before,
                r.triangles_after,
                100.0 * r.triangles_after as f64 / r.triangles_before.max(1) as f64,
                r.out.display()
            );
            println!(
                "{}",
                serde_json::json!({"files": r.files.len(), "decimated_now": redone, "triangles_before": r.triangles_before, "triangles_after": r.triangles_after, "ratio": r.ratio, "out": r.out})
            );
        }
        Err(e) => {
            eprintln!("rt-render-meshes: {e:#}");
            std::process::exit(1)
        }
    }
}
