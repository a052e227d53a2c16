//! Contact sheets: every k-th frame of an episode in a grid, one row block per camera, the goal
//! image first in a green frame, so a user can see at a glance what was recorded.

use std::path::Path;

use crate::error::{DataError, Result};
use crate::reader::EpisodeData;
use crate::sampler::goal_frame;

const BORDER: usize = 2;

/// Renders the sheet as RGB8: returns (width, height, pixels).
pub fn contact_sheet(
    data: &EpisodeData,
    every: usize,
    columns: usize,
) -> Result<(usize, usize, Vec<u8>)> {
    let cams = &data.meta.info.cameras;
    if cams.is_empty() {
        return Err(DataError::Invalid(format!(
            "episode `{}` has no video to preview",
            data.meta.info.episode_id
        )));
    }
    let every = every.max(1);
    let columns = columns.max(2);
    let steps: Vec<usize> = (0..data.num_steps()).step_by(every).collect();
    // Tiles per camera: the goal, then the sampled steps.
    let tiles = steps.len() + 1;
    let rows_per_cam = tiles.div_ceil(columns);
    let tile_w = cams.iter().map(|c| c.width as usize).max().unwrap_or(0) + 2 * BORDER;
    let tile_h = cams.iter().map(|c| c.height as usize).max().unwrap_or(0) + 2 * BORDER;
    let (w, h) = (columns * tile_w, cams.len() * rows_per_cam * tile_h);
    let mut px = vec![32u8; w * h * 3];
    for (c, cam) in cams.iter().enumerate() {
        for tile in 0..tiles {
            let (frame, color) = if tile == 0 {
                (goal_frame(data, c), [40, 200, 60])
            } else {
                let t = steps[tile - 1];
                let success = data
                    .meta
                    .first_success_step
                    .is_some_and(|s| t >= s as usize);
                (
                    data.frame(c, t),
                    if success {
                        [40, 120, 220]
                    } else {
                        [32, 32, 32]
                    },
                )
            };
            let row = c * rows_per_cam + tile / columns;
            let col = tile % columns;
            let (x0, y0) = (col * tile_w, row * tile_h);
            for y in 0..tile_h {
                for x in 0..tile_w {
                    let i = ((y0 + y) * w + x0 + x) * 3;
                    px[i..i + 3].copy_from_slice(&color);
                }
            }
            let (fw, fh) = (cam.width as usize, cam.height as usize);
            for y in 0..fh {
                let dst = ((y0 + BORDER + y) * w + x0 + BORDER) * 3;
                px[dst..dst + fw * 3].copy_from_slice(&frame[y * fw * 3..(y + 1) * fw * 3]);
            }
        }
    }
    Ok((w, h, px))
}

/// Writes an RGB8 image as PNG, atomically.
pub fn write_png(path: &Path, width: usize, height: usize, rgb: &[u8]) -> Result<()> {
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, width as u32, height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc
            .write_header()
            .map_err(|e| DataError::Invalid(format!("{}: {e}", path.display())))?;
        w.write_image_data(rgb)
            .map_err(|e| DataError::Invalid(format!("{}: {e}", path.display())))?;
    }
    crate::dataset::write_atomic(path, &bytes)
}

/// Reads an RGB8 PNG (as `write_png` writes them): width, height, pixels.
pub fn read_png(path: &Path) -> Result<(u32, u32, Vec<u8>)> {
    let bad = |e: &dyn std::fmt::Display| DataError::Invalid(format!("{}: {e}", path.display()));
    let file = std::fs::File::open(path).map_err(|e| bad(&e))?;
    let mut png = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .map_err(|e| bad(&e))?;
    let mut px = vec![0; png.output_buffer_size()];
    let info = png.next_frame(&mut px).map_err(|e| bad(&e))?;
    if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
        return Err(bad(&"not an RGB8 PNG"));
    }
    px.truncate(info.buffer_size());
    Ok((info.width, info.height, px))
}
