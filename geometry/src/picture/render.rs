//! A software rasteriser for looking at faces without a GPU: orthographic
//! view along -z (the preprocessed frame has the face towards +z), a
//! z-buffer, per-pixel interpolated normals with a head light, per-vertex
//! colours (an error heatmap) when the mesh has them, into an [`Image`].
//!
//! Several meshes render side by side in one picture with the same framing,
//! so their shapes compare directly; a colour bar with its scale in mm
//! (a 3x5 pixel font for the digits) goes on the right of a heatmap.
use crate::TriMesh;
use crate::error::{GeometryError, Result, ensure};
use crate::picture::colormap::viridis;
use crate::picture::image::{Image, draw_text};
use glam::DVec3;
use rayon::prelude::*;

/// Panel size and colours of a render.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Pixels per panel (one panel per mesh).
    pub width: u32,
    /// Panel height in pixels.
    pub height: u32,
    /// Colour where no mesh is.
    pub background: [u8; 3],
    /// Colour of a mesh without per-vertex colours.
    pub base_color: [u8; 3],
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            width: 512,
            height: 512,
            background: [255, 255, 255],
            base_color: [200, 200, 200],
        }
    }
}

/// What the panels show: the x-y square centred on `centre` with half side
/// `half_extent` (world units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Centre of the shown square (its z is ignored).
    pub centre: DVec3,
    /// Half the side of the shown square, in world units.
    pub half_extent: f64,
}

impl View {
    /// Frames all meshes, with a 5 % margin.
    pub fn fit(meshes: &[&TriMesh]) -> Option<View> {
        let (lo, hi) = meshes
            .iter()
            .filter_map(|m| m.bounds())
            .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)))?;
        let half = 0.5 * (hi.x - lo.x).max(hi.y - lo.y) * 1.05;
        Some(View {
            centre: 0.5 * (lo + hi),
            half_extent: if half > 0.0 { half } else { 1.0 },
        })
    }
}

/// Light direction (towards the light), from the viewer's upper left.
fn light() -> DVec3 {
    DVec3::new(-0.3, 0.4, 1.0).normalize()
}

/// Renders one mesh.
pub fn render(mesh: &TriMesh, view: &View, opts: &RenderOptions) -> Image {
    let (w, h) = (opts.width, opts.height);
    let mut img = Image::new(w, h, opts.background);
    let mut depth = vec![f64::NEG_INFINITY; (w * h) as usize];
    let normals = match &mesh.normals {
        Some(n) if n.len() == mesh.vertices.len() => n.clone(),
        _ => mesh.vertex_normals(),
    };
    let scale = 0.5 * w.min(h) as f64 / view.half_extent;
    let screen: Vec<DVec3> = mesh
        .vertices
        .iter()
        .map(|v| {
            let d = *v - view.centre;
            DVec3::new(
                0.5 * w as f64 + d.x * scale,
                0.5 * h as f64 - d.y * scale,
                v.z,
            )
        })
        .collect();
    let color = |i: usize| -> DVec3 {
        let c = mesh.colors.as_ref().map_or(opts.base_color, |c| c[i]);
        DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64)
    };
    let l = light();
    for tri in &mesh.triangles {
        let [a, b, c] = tri.map(|i| i as usize);
        let (pa, pb, pc) = (screen[a], screen[b], screen[c]);
        let area = (pb.x - pa.x) * (pc.y - pa.y) - (pb.y - pa.y) * (pc.x - pa.x);
        if area.abs() < 1e-12 {
            continue;
        }
        let x0 = pa.x.min(pb.x).min(pc.x).floor().max(0.0) as u32;
        let x1 = (pa.x.max(pb.x).max(pc.x).ceil().min(w as f64 - 1.0)).max(0.0) as u32;
        let y0 = pa.y.min(pb.y).min(pc.y).floor().max(0.0) as u32;
        let y1 = (pa.y.max(pb.y).max(pc.y).ceil().min(h as f64 - 1.0)).max(0.0) as u32;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                // Barycentric coordinates by edge functions.
                let wa = ((pb.x - px) * (pc.y - py) - (pb.y - py) * (pc.x - px)) / area;
                let wb = ((pc.x - px) * (pa.y - py) - (pc.y - py) * (pa.x - px)) / area;
                let wc = 1.0 - wa - wb;
                if wa < 0.0 || wb < 0.0 || wc < 0.0 {
                    continue;
                }
                let z = wa * pa.z + wb * pb.z + wc * pc.z;
                let k = (y * w + x) as usize;
                if z <= depth[k] {
                    continue;
                }
                depth[k] = z;
                let mut n =
                    (wa * normals[a] + wb * normals[b] + wc * normals[c]).normalize_or_zero();
                // Two-sided: a normal facing away from the viewer is flipped.
                if n.z < 0.0 {
                    n = -n;
                }
                let shade = 0.3 + 0.7 * n.dot(l).max(0.0);
                let rgb = (wa * color(a) + wb * color(b) + wc * color(c)) * shade;
                img.pixels[k] = [rgb.x, rgb.y, rgb.z].map(|v| v.round().clamp(0.0, 255.0) as u8);
            }
        }
    }
    img
}

/// A vertical colour bar for [0, max_mm], `height` pixels, labelled.
pub fn color_bar(max_mm: f64, height: u32, background: [u8; 3]) -> Image {
    let (bar_w, margin, px) = (24u32, 16u32, 3u32);
    let label = |v: f64| format!("{v:.2}");
    let text_w = 4 * px * (label(max_mm).len() as u32 + 3);
    let mut img = Image::new(margin + bar_w + 8 + text_w, height, background);
    let (top, bottom) = (margin, height.saturating_sub(margin));
    let span = (bottom - top).max(1);
    for y in top..bottom {
        let t = 1.0 - (y - top) as f64 / span as f64;
        for x in margin..margin + bar_w {
            img.set(x, y, viridis(t));
        }
    }
    let ink = [0, 0, 0];
    for (t, v) in [(1.0, max_mm), (0.5, 0.5 * max_mm), (0.0, 0.0)] {
        let y = bottom as f64 - t * span as f64;
        let ty = (y - 2.5 * px as f64).clamp(0.0, (height - 5 * px) as f64) as u32;
        draw_text(
            &mut img,
            &format!("{} mm", label(v)),
            margin + bar_w + 8,
            ty,
            px,
            ink,
        );
    }
    img
}

/// Renders meshes side by side (same framing), with a colour bar for
/// [0, max_mm] on the right when `bar_mm` is given.
pub fn render_panels(
    meshes: &[TriMesh],
    opts: &RenderOptions,
    bar_mm: Option<f64>,
) -> Result<Image> {
    ensure!(!meshes.is_empty(), "nothing to render");
    ensure!(
        opts.width >= 32 && opts.height >= 32,
        "panels of {}x{} pixels are too small (at least 32x32)",
        opts.width,
        opts.height
    );
    let refs: Vec<&TriMesh> = meshes.iter().collect();
    let view = View::fit(&refs)
        .ok_or_else(|| GeometryError::Invalid("the meshes have no vertices".into()))?;
    let panels: Vec<Image> = meshes.par_iter().map(|m| render(m, &view, opts)).collect();
    let bar = bar_mm.map(|mm| color_bar(mm, opts.height, opts.background));
    let width = opts.width * meshes.len() as u32 + bar.as_ref().map_or(0, |b| b.width);
    let mut img = Image::new(width, opts.height, opts.background);
    for (i, p) in panels.iter().enumerate() {
        img.blit(p, i as u32 * opts.width, 0);
    }
    if let Some(b) = &bar {
        img.blit(b, opts.width * meshes.len() as u32, 0);
    }
    Ok(img)
}

/// Rows of panels stacked top to bottom, each with its label on the left;
/// `header` labels the columns above the first row.
pub fn stack_rows(
    rows: &[Image],
    labels: &[String],
    header: &[String],
    column_width: u32,
) -> Image {
    let px = 3;
    let label_w = labels
        .iter()
        .map(|l| l.len() as u32 * 4 * px + 2 * px)
        .max()
        .unwrap_or(0);
    let header_h = if header.is_empty() { 0 } else { 7 * px };
    let width = label_w + rows.iter().map(|r| r.width).max().unwrap_or(0);
    let height = header_h + rows.iter().map(|r| r.height).sum::<u32>();
    let mut img = Image::new(width, height, [255, 255, 255]);
    for (i, h) in header.iter().enumerate() {
        draw_text(
            &mut img,
            h,
            label_w + i as u32 * column_width + px,
            px,
            px,
            [0, 0, 0],
        );
    }
    let mut y = header_h;
    for (r, label) in rows
        .iter()
        .zip(labels.iter().map(Some).chain(std::iter::repeat(None)))
    {
        img.blit(r, label_w, y);
        if let Some(l) = label {
            draw_text(&mut img, l, px, y + r.height / 2, px, [0, 0, 0]);
        }
        y += r.height;
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad(z: f64, color: Option<[u8; 3]>) -> TriMesh {
        let v = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .map(|(x, y)| DVec3::new(x, y, z))
            .to_vec();
        let mut m = TriMesh::new(v, vec![[0, 1, 2], [0, 2, 3]]);
        m.colors = color.map(|c| vec![c; 4]);
        m
    }

    #[test]
    fn a_facing_quad_fills_its_square_and_the_nearer_surface_wins() {
        let view = View {
            centre: DVec3::ZERO,
            half_extent: 2.0,
        };
        let opts = RenderOptions {
            width: 64,
            height: 64,
            ..Default::default()
        };
        let img = render(&quad(0.0, None), &view, &opts);
        // The quad covers the middle half of the picture.
        assert_eq!(img.get(2, 2), opts.background);
        assert_ne!(img.get(32, 32), opts.background);
        assert_ne!(img.get(17, 17), opts.background);
        assert_eq!(img.get(14, 32), opts.background);
        // Lit head-on-ish: base colour times 0.3 + 0.7 n.l.
        let expect = (200.0 * (0.3 + 0.7 * light().z)).round() as u8;
        assert_eq!(img.get(32, 32), [expect; 3]);
        // Two quads, red in front (z larger): red shows, whatever the order.
        let mut both = quad(-0.5, Some([0, 0, 255]));
        let red = quad(0.5, Some([255, 0, 0]));
        both.triangles
            .extend(red.triangles.iter().map(|t| t.map(|i| i + 4)));
        both.vertices.extend(red.vertices);
        both.colors.as_mut().unwrap().extend(red.colors.unwrap());
        let px = render(&both, &view, &opts).get(32, 32);
        assert!(px[0] > 100 && px[2] == 0, "{px:?}");
    }

    #[test]
    fn panels_and_colour_bar_make_one_png() {
        let img = render_panels(
            &[quad(0.0, None), quad(0.1, None)],
            &RenderOptions::default(),
            Some(2.0),
        )
        .unwrap();
        assert!(img.width > 1024 && img.height == 512);
        // Bar: the top is the colour of the maximum.
        let bar_x = 1024 + 16 + 5;
        assert_eq!(img.get(bar_x, 16), viridis(1.0));
        let bytes = img.png_bytes().unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (img.width, img.height));
        assert_eq!(&buf[..3], &img.pixels[0]);
        assert!(render_panels(&[], &RenderOptions::default(), None).is_err());
    }
}
