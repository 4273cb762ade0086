//! Decimated render meshes: `scripts/setup` runs `rt-render-meshes`, which reads every STL of a
//! robot's mesh folder, welds identical vertices, simplifies with meshoptimizer to a fraction of
//! the triangles and writes a binary STL of the same name into the render-mesh folder. Only the
//! renderer's model uses them; physics keeps the originals.

use std::path::{Path, PathBuf};

/// A triangle soup: positions and triangle indices.
#[derive(Debug, Clone, Default)]
pub struct Mesh {
    /// Vertex positions.
    pub positions: Vec<[f32; 3]>,
    /// Three indices per triangle.
    pub indices: Vec<u32>,
}

impl Mesh {
    /// Triangles.
    pub fn triangles(&self) -> usize {
        self.indices.len() / 3
    }
}

/// Reads a binary or ASCII STL (one vertex per triangle corner, not welded).
pub fn read_stl(path: &Path) -> anyhow::Result<Mesh> {
    let bytes = std::fs::read(path).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))?;
    let mut m = Mesh::default();
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes(bytes[80..84].try_into().expect("4 bytes")) as usize;
        if bytes.len() == 84 + 50 * n {
            m.positions.reserve(3 * n);
            for t in 0..n {
                let base = 84 + 50 * t + 12;
                for v in 0..3 {
                    let mut p = [0f32; 3];
                    for (k, c) in p.iter_mut().enumerate() {
                        let o = base + 12 * v + 4 * k;
                        *c = f32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes"));
                    }
                    m.positions.push(p);
                }
            }
            m.indices = (0..m.positions.len() as u32).collect();
            return Ok(m);
        }
    }
    let text = String::from_utf8_lossy(&bytes);
    for line in text.lines() {
        let l = line.trim_start();
        if let Some(rest) = l.strip_prefix("vertex") {
            let v: Vec<f32> = rest.split_whitespace().filter_map(|x| x.parse().ok()).collect();
            anyhow::ensure!(v.len() == 3, "{}: malformed ASCII STL vertex line '{line}'", path.display());
            m.positions.push([v[0], v[1], v[2]]);
        }
    }
    anyhow::ensure!(
        !m.positions.is_empty() && m.positions.len() % 3 == 0,
        "{}: neither a binary nor an ASCII STL with triangles",
        path.display()
    );
    m.indices = (0..m.positions.len() as u32).collect();
    Ok(m)
}

/// Writes a binary STL (normals from the winding).
pub fn write_stl(path: &Path, m: &Mesh) -> anyhow::Result<()> {
    let n = m.triangles();
    let mut out = Vec::with_capacity(84 + 50 * n);
    let mut header = [0u8; 80];
    let tag = b"g1rt decimated render mesh";
    header[..tag.len()].copy_from_slice(tag);
    out.extend_from_slice(&header);
    out.extend_from_slice(&(n as u32).to_le_bytes());
    for t in m.indices.chunks_exact(3) {
        let [a, b, c] = [m.positions[t[0] as usize], m.positions[t[1] as usize], m.positions[t[2] as usize]];
        let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let mut nrm = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
        let len = (nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]).sqrt();
        if len > 0.0 {
            nrm.iter_mut().for_each(|x| *x /= len);
        }
        for p in [nrm, a, b, c] {
            for x in p {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        out.extend_from_slice(&[0, 0]);
    }
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, &out).map_err(|e| anyhow::anyhow!("cannot write {}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| anyhow::anyhow!("cannot rename {} to {}: {e}", tmp.display(), path.display()))?;
    Ok(())
}

/// Welds identical positions, then simplifies to about `ratio` of the triangles (never below
/// `min_triangles`). Returns the decimated mesh.
pub fn decimate(m: &Mesh, ratio: f64, min_triangles: usize) -> Mesh {
    let (unique, remap) = meshopt::generate_vertex_remap(&m.positions, Some(&m.indices));
    let indices = meshopt::remap_index_buffer(Some(&m.indices), m.positions.len(), &remap);
    let positions: Vec<[f32; 3]> = meshopt::remap_vertex_buffer(&m.positions, unique, &remap);
    let tris = indices.len() / 3;
    let target_tris = ((tris as f64 * ratio).round() as usize).max(min_triangles).min(tris);
    let bytes = meshopt::typed_to_bytes(&positions);
    let adapter = meshopt::VertexDataAdapter::new(bytes, 12, 0).expect("12-byte positions");
    // A target error of 2 % of the mesh extent: detail a 320×240 camera cannot resolve anyway.
    let mut out = meshopt::simplify(&indices, &adapter, target_tris * 3, 0.02, meshopt::SimplifyOptions::None, None);
    if out.len() / 3 > target_tris * 2 {
        // Error-bounded simplification stopped early (thin features): topology-free fallback.
        out = meshopt::simplify_sloppy(&indices, &adapter, target_tris * 3, 0.02, None);
    }
    if out.is_empty() {
        out = indices.clone();
    }
    Mesh { positions, indices: out }
}

/// One file's outcome.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FileReport {
    /// File name.
    pub file: String,
    /// Triangles before.
    pub triangles_before: usize,
    /// Triangles after.
    pub triangles_after: usize,
    /// Skipped: the output was already up to date.
    pub up_to_date: bool,
}

/// What a decimation run did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Report {
    /// Source folder.
    pub src: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Target ratio.
    pub ratio: f64,
    /// Triangles before, all files.
    pub triangles_before: usize,
    /// Triangles after, all files.
    pub triangles_after: usize,
    /// Per file.
    pub files: Vec<FileReport>,
}

/// Name of the stamp file in the output folder (holds the ratio; a different ratio redoes all).
pub const STAMP: &str = "decimation.json";

/// Decimates every `.stl`/`.STL` of `src` into `out` (same names). Idempotent: a file whose output
/// is newer than its source (and was made with the same ratio) is only counted.
pub fn decimate_dir(src: &Path, out: &Path, ratio: f64) -> anyhow::Result<Report> {
    anyhow::ensure!(ratio > 0.0 && ratio <= 1.0, "ratio must be in (0, 1], found {ratio}");
    std::fs::create_dir_all(out).map_err(|e| anyhow::anyhow!("cannot create {}: {e}", out.display()))?;
    let stamp = out.join(STAMP);
    let old: Option<serde_json::Value> = std::fs::read_to_string(&stamp).ok().and_then(|t| serde_json::from_str(&t).ok());
    let same_ratio = old.as_ref().and_then(|v| v["ratio"].as_f64()).is_some_and(|r| (r - ratio).abs() < 1e-12);
    let old_files: std::collections::BTreeMap<String, (usize, usize)> = old
        .as_ref()
        .and_then(|v| v["files"].as_array().cloned())
        .unwrap_or_default()
        .iter()
        .filter_map(|f| {
            Some((f["file"].as_str()?.to_string(), (f["triangles_before"].as_u64()? as usize, f["triangles_after"].as_u64()? as usize)))
        })
        .collect();
    let mut entries: Vec<PathBuf> = std::fs::read_dir(src)
        .map_err(|e| anyhow::anyhow!("cannot read the mesh folder {}: {e}", src.display()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("stl")))
        .collect();
    entries.sort();
    let mut rep = Report { src: src.into(), out: out.into(), ratio, triangles_before: 0, triangles_after: 0, files: vec![] };
    for p in entries {
        let name = p.file_name().expect("file").to_string_lossy().into_owned();
        let dst = out.join(&name);
        let newer = |a: &Path, b: &Path| -> bool {
            match (std::fs::metadata(a).and_then(|m| m.modified()), std::fs::metadata(b).and_then(|m| m.modified())) {
                (Ok(x), Ok(y)) => x >= y,
                _ => false,
            }
        };
        let fr = match old_files.get(&name) {
            Some(&(before, after)) if same_ratio && newer(&dst, &p) => {
                FileReport { file: name, triangles_before: before, triangles_after: after, up_to_date: true }
            }
            _ => {
                let m = read_stl(&p)?;
                let d = decimate(&m, ratio, 12);
                write_stl(&dst, &d)?;
                FileReport { file: name, triangles_before: m.triangles(), triangles_after: d.triangles(), up_to_date: false }
            }
        };
        rep.triangles_before += fr.triangles_before;
        rep.triangles_after += fr.triangles_after;
        rep.files.push(fr);
    }
    std::fs::write(&stamp, serde_json::to_string_pretty(&rep)?).map_err(|e| anyhow::anyhow!("cannot write {}: {e}", stamp.display()))?;
    Ok(rep)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A UV sphere with duplicated corners (as STL stores it).
    fn sphere(n: usize) -> Mesh {
        let mut m = Mesh::default();
        let p = |i: usize, j: usize| {
            let th = std::f32::consts::PI * i as f32 / n as f32;
            let ph = 2.0 * std::f32::consts::PI * j as f32 / n as f32;
            [th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()]
        };
        for i in 0..n {
            for j in 0..n {
                for v in [p(i, j), p(i + 1, j), p(i + 1, j + 1), p(i, j), p(i + 1, j + 1), p(i, j + 1)] {
                    m.positions.push(v);
                }
            }
        }
        m.indices = (0..m.positions.len() as u32).collect();
        m
    }

    #[test]
    fn decimation_reduces_triangles_and_round_trips_through_stl() {
        let m = sphere(64);
        let d = decimate(&m, 0.1, 12);
        eprintln!("sphere: {} → {} triangles", m.triangles(), d.triangles());
        assert!(d.triangles() < m.triangles() / 4, "{} → {}", m.triangles(), d.triangles());
        assert!(d.triangles() >= 12);
        let dir = std::env::temp_dir().join(format!("g1rt-meshes-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("s.stl");
        write_stl(&f, &d).unwrap();
        let back = read_stl(&f).unwrap();
        assert_eq!(back.triangles(), d.triangles());
        std::fs::remove_dir_all(&dir).ok();
    }
}
