//! Eval videos: the environment's frames beside the world model's
//! reconstruction of them, as an animated GIF.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::{ensure, Context, Result};
use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, Frame, Rgba, RgbaImage};

/// A sequence of `count` HWC RGB uint8 frames stored back to back.
#[derive(Debug, Clone, Copy)]
pub struct Frames<'a> {
    pub data: &'a [u8],
    pub count: usize,
    pub height: usize,
    pub width: usize,
}

impl Frames<'_> {
    fn check(&self, what: &str) -> Result<()> {
        ensure!(self.count > 0, "{what}: no frames");
        ensure!(
            self.data.len() == self.count * self.height * self.width * 3,
            "{what}: {} bytes do not make {} frames of {}x{}x3",
            self.data.len(),
            self.count,
            self.height,
            self.width
        );
        Ok(())
    }

    fn pixel(&self, t: usize, y: usize, x: usize) -> [u8; 3] {
        let i = ((t * self.height + y) * self.width + x) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }
}

/// Gap between the two panels, in source pixels.
const GAP: usize = 2;

/// Writes an animated GIF whose frame `t` shows `env[t]` on the left and
/// `recon[t]` on the right, each enlarged `scale` times (nearest neighbour),
/// playing at `fps` frames per second and looping.
pub fn write_comparison_gif(
    path: &Path,
    env: Frames<'_>,
    recon: Frames<'_>,
    fps: u32,
    scale: u32,
) -> Result<()> {
    env.check("environment frames")?;
    recon.check("reconstructed frames")?;
    ensure!(
        (env.count, env.height, env.width) == (recon.count, recon.height, recon.width),
        "environment frames are {}x{}x{}, reconstructions {}x{}x{}: they must match",
        env.count,
        env.height,
        env.width,
        recon.count,
        recon.height,
        recon.width
    );
    write_panels_gif(path, &[env, recon], fps, scale)
}

/// Writes an animated GIF whose frame `t` shows `panels[k][t]` side by side,
/// left to right, with a white gap between them, each enlarged `scale` times
/// (nearest neighbour), playing at `fps` frames per second and looping.
/// Every panel must hold the same number of frames of the same size.
pub fn write_panels_gif(path: &Path, panels: &[Frames<'_>], fps: u32, scale: u32) -> Result<()> {
    let first = panels.first().context("a video needs at least one panel")?;
    for (k, p) in panels.iter().enumerate() {
        p.check(&format!("panel {k}"))?;
        ensure!(
            (p.count, p.height, p.width) == (first.count, first.height, first.width),
            "panel {k} is {}x{}x{}, panel 0 {}x{}x{}: they must match",
            p.count,
            p.height,
            p.width,
            first.count,
            first.height,
            first.width
        );
    }
    ensure!(
        (1..=100).contains(&fps),
        "video fps must be in 1..=100, got {fps}"
    );
    ensure!(
        (1..=8).contains(&scale),
        "video scale must be in 1..=8, got {scale}"
    );
    let s = scale as usize;
    let (h, w) = (first.height, first.width);
    let n = panels.len();
    let out_w = (n * w + (n - 1) * GAP) * s;
    let out_h = h * s;
    let file = File::create(path).with_context(|| format!("creating video {}", path.display()))?;
    let mut encoder = GifEncoder::new_with_speed(BufWriter::new(file), 10);
    encoder
        .set_repeat(Repeat::Infinite)
        .with_context(|| format!("writing {}", path.display()))?;
    let delay = Delay::from_numer_denom_ms(1000, fps);
    for t in 0..first.count {
        let image = RgbaImage::from_fn(out_w as u32, out_h as u32, |x, y| {
            let (x, y) = (x as usize / s, y as usize / s);
            let (k, within) = (x / (w + GAP), x % (w + GAP));
            let rgb = if within < w {
                panels[k].pixel(t, y, within)
            } else {
                [255, 255, 255]
            };
            Rgba([rgb[0], rgb[1], rgb[2], 255])
        });
        encoder
            .encode_frame(Frame::from_parts(image, 0, 0, delay))
            .with_context(|| format!("writing frame {t} of {}", path.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::AnimationDecoder;

    /// The frames of the GIF at `path`.
    fn decode_gif(path: &Path) -> Vec<Frame> {
        let file = std::io::BufReader::new(File::open(path).unwrap());
        image::codecs::gif::GifDecoder::new(file)
            .unwrap()
            .into_frames()
            .collect_frames()
            .unwrap()
    }

    #[test]
    fn gif_holds_both_panels_for_every_frame() {
        let (t, h, w) = (3, 4, 5);
        let env: Vec<u8> = (0..t * h * w * 3)
            .map(|i| if i % 3 == 0 { 250 } else { 0 })
            .collect(); // red
        let recon: Vec<u8> = (0..t * h * w * 3)
            .map(|i| if i % 3 == 2 { 250 } else { 0 })
            .collect(); // blue
        let path = std::env::temp_dir().join(format!("drive-video-{}.gif", std::process::id()));
        let env_f = Frames {
            data: &env,
            count: t,
            height: h,
            width: w,
        };
        let recon_f = Frames {
            data: &recon,
            count: t,
            height: h,
            width: w,
        };
        write_comparison_gif(&path, env_f, recon_f, 10, 2).unwrap();
        let decoded = decode_gif(&path);
        assert_eq!(decoded.len(), t);
        let img = decoded[0].buffer();
        assert_eq!(
            img.dimensions(),
            (((2 * w + GAP) * 2) as u32, (h * 2) as u32)
        );
        let left = img.get_pixel(1, 1).0;
        let right = img.get_pixel(img.width() - 2, 1).0;
        assert!(
            left[0] > 200 && left[2] < 50,
            "left panel should be red: {left:?}"
        );
        assert!(
            right[2] > 200 && right[0] < 50,
            "right panel should be blue: {right:?}"
        );
        let short = Frames {
            data: &env[..10],
            count: t,
            height: h,
            width: w,
        };
        assert!(write_comparison_gif(&path, short, recon_f, 10, 2).is_err());
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn three_panels_sit_left_to_right_with_gaps() {
        let (t, h, w) = (2, 3, 4);
        let colour = |c: usize| -> Vec<u8> {
            (0..t * h * w * 3)
                .map(|i| if i % 3 == c { 240 } else { 0 })
                .collect()
        };
        let (r, g, b) = (colour(0), colour(1), colour(2));
        fn frames(data: &[u8], (count, height, width): (usize, usize, usize)) -> Frames<'_> {
            Frames {
                data,
                count,
                height,
                width,
            }
        }
        let shape = (t, h, w);
        let path = std::env::temp_dir().join(format!("drive-panels-{}.gif", std::process::id()));
        write_panels_gif(
            &path,
            &[frames(&r, shape), frames(&g, shape), frames(&b, shape)],
            10,
            1,
        )
        .unwrap();
        let decoded = decode_gif(&path);
        assert_eq!(decoded.len(), t);
        let img = decoded[1].buffer();
        assert_eq!(img.dimensions(), ((3 * w + 2 * GAP) as u32, h as u32));
        for (k, channel) in [0usize, 1, 2].into_iter().enumerate() {
            let px = img.get_pixel((k * (w + GAP) + 1) as u32, 1).0;
            assert!(px[channel] > 200, "panel {k}: {px:?}");
            assert!(
                (0..3).filter(|&c| c != channel).all(|c| px[c] < 50),
                "panel {k}: {px:?}"
            );
        }
        let gap = img.get_pixel(w as u32, 0).0;
        assert_eq!(&gap[..3], &[255, 255, 255]);
        let fewer = Frames {
            data: &r[..h * w * 3],
            count: 1,
            height: h,
            width: w,
        };
        assert!(write_panels_gif(&path, &[frames(&r, shape), fewer], 10, 1).is_err());
        assert!(write_panels_gif(&path, &[], 10, 1).is_err());
        let _ = std::fs::remove_file(&path);
    }
}
