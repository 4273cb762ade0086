//! `rt-camera-snapshot PIPELINE.toml OUT_DIR [--repeats N] [--set KEY=VALUE]...`: renders the
//! pipeline's two head cameras at its initial state into `OUT_DIR/<camera name>.png` (no other
//! process needed) and prints `{"render_ms_mean", "render_triangles", ...}`. For checking a camera
//! mount and for timing the renderer alone.
use mujoco_rs::renderer::png;

fn main() {
    if let Err(e) = run() {
        eprintln!("rt-camera-snapshot: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut pos = Vec::new();
    let mut sets = Vec::new();
    let mut repeats = 1u32;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--repeats" => repeats = it.next().ok_or_else(|| anyhow::anyhow!("--repeats needs a value"))?.parse()?,
            "--set" => sets.push(it.next().ok_or_else(|| anyhow::anyhow!("--set needs KEY=VALUE"))?.clone()),
            _ => pos.push(a.clone()),
        }
    }
    anyhow::ensure!(pos.len() == 2, "usage: rt-camera-snapshot PIPELINE.toml OUT_DIR [--repeats N] [--set KEY=VALUE]...");
    let path = std::path::Path::new(&pos[0]);
    let mut v: toml::Value = toml::from_str(&std::fs::read_to_string(path)?)?;
    for s in &sets {
        rt_pipeline::apply_set(&mut v, s).map_err(|e| anyhow::anyhow!(e))?;
    }
    let p: rt_pipeline::Pipeline = rt_common::config::from_value(path, v)?;
    p.validate(path)?;
    let (imgs, ms, rep) = rt_sim::camera::snapshot(&p, None, repeats)?;
    let c = p.cameras.as_ref().expect("cameras");
    let out = std::path::Path::new(&pos[1]);
    std::fs::create_dir_all(out)?;
    for (img, name) in imgs.iter().zip(&c.names) {
        let f = out.join(format!("{name}.png"));
        let mut enc = png::Encoder::new(std::io::BufWriter::new(std::fs::File::create(&f)?), c.width_px, c.height_px);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header()?.write_image_data(img)?;
        eprintln!("rt-camera-snapshot: wrote {}", f.display());
    }
    println!(
        "{}",
        serde_json::json!({"width_px": c.width_px, "height_px": c.height_px, "render_ms_mean": ms, "repeats": repeats,
            "render_triangles": rep.render_triangles, "decimated_meshes": rep.decimated_meshes, "full_res_meshes": rep.full_res_meshes,
            "duplicate_geoms_hidden": rep.duplicate_geoms_hidden})
    );
    Ok(())
}
