//! Pictures for people: the ground truth of a world (walls coloured by material, the observable region,
//! the true trajectory) with optional points (e.g. radar detections projected with the true pose), as
//! an RGB PNG in the map frame (first row = max y).

use crate::truth::{GridGeometry, TimedPose, Visibility, observable, rasterize_segment, world_geometry};
use crate::world::World;

/// PNG encoding failure.
#[derive(Debug, thiserror::Error)]
#[error("png: {0}")]
pub struct RenderError(String);

fn material_color(name: &str) -> [u8; 3] {
    match name {
        "concrete" => [40, 40, 40],
        "metal" => [30, 60, 200],
        "plastic" => [200, 120, 0],
        "cardboard" => [150, 100, 40],
        "glass" => [0, 170, 170],
        "wood" => [120, 70, 20],
        "drywall" => [110, 110, 110],
        _ => [0, 0, 0],
    }
}

/// Points to draw, each with a colour.
#[derive(Debug, Clone, Default)]
pub struct Overlay {
    /// map-frame points and their colours
    pub points: Vec<([f64; 2], [u8; 3])>,
}

/// Render the truth of `world` at `resolution_m` with the observable region along `traj` and `overlay`.
pub fn truth_png(
    world: &World,
    traj: &[TimedPose],
    resolution_m: f64,
    overlay: &Overlay,
    scale: u32,
) -> Result<Vec<u8>, RenderError> {
    let g: GridGeometry = world_geometry(world, resolution_m);
    let obs = observable(world, traj, g, &Visibility::default());
    let (w, h) = (g.width, g.height);
    let mut rgb = vec![[205u8, 205, 205]; w * h];
    for (i, px) in rgb.iter_mut().enumerate() {
        if obs.line_of_sight.cells[i] {
            *px = [250, 250, 250];
        } else if obs.reach.cells[i] {
            *px = [225, 225, 225];
        }
    }
    for (seg, map_seg) in world.segments.iter().zip(world.segments_in_map()) {
        let mut m = crate::truth::Mask::new(g);
        rasterize_segment(&mut m, map_seg.a_m, map_seg.b_m);
        let c = material_color(world.material_name(seg));
        for (px, on) in rgb.iter_mut().zip(&m.cells) {
            if *on {
                *px = c;
            }
        }
    }
    for p in traj {
        if let Some((cx, cy)) = g.cell_of([p.x_m, p.y_m])
            && let Some(px) = rgb.get_mut(cy * w + cx)
        {
            *px = [0, 160, 0];
        }
    }
    for (p, c) in &overlay.points {
        if let Some((cx, cy)) = g.cell_of(*p)
            && let Some(px) = rgb.get_mut(cy * w + cx)
        {
            *px = *c;
        }
    }
    let s = scale.max(1) as usize;
    let mut img = Vec::with_capacity(w * h * s * s * 3);
    for y in (0..h).rev() {
        let mut line = Vec::with_capacity(w * s * 3);
        for x in 0..w {
            let px = rgb.get(y * w + x).copied().unwrap_or([0, 0, 0]);
            for _ in 0..s {
                line.extend_from_slice(&px);
            }
        }
        for _ in 0..s {
            img.extend_from_slice(&line);
        }
    }
    encode_rgb(&img, w * s, h * s)
}

/// An RGB image (rows top first, 3 bytes a pixel) as PNG bytes.
pub(crate) fn encode_rgb(img: &[u8], width: usize, height: usize) -> Result<Vec<u8>, RenderError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width as u32, height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(|e| RenderError(e.to_string()))?;
        wr.write_image_data(img).map_err(|e| RenderError(e.to_string()))?;
        wr.finish().map_err(|e| RenderError(e.to_string()))?;
    }
    Ok(out)
}
