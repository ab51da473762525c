//! Headless rendering of a [`Physics`] through mujoco-rs's EGL renderer
//! (Mesa llvmpipe on machines without a GPU), giving the same pixels as
//! dm_control's `physics.render` for the same state.

use anyhow::{anyhow, Context, Result};
use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;

use super::physics::Physics;
use crate::env::Frame;

/// Picks the EGL platform before the first GL context when the user has
/// not: "surfaceless" Mesa needs no display server. Like dm_control's
/// `MUJOCO_GL=egl`, an explicit `EGL_PLATFORM` wins.
fn prepare_headless_egl() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if std::env::var_os("EGL_PLATFORM").is_none() && std::env::var_os("DISPLAY").is_none() {
            // SAFETY: runs once, before any renderer thread reads the
            // environment through EGL.
            unsafe { std::env::set_var("EGL_PLATFORM", "surfaceless") };
        }
    });
}

/// How a frame is drawn. `Exact` is dm_control's (the model's shadow map
/// and multisampling), pixel for pixel. The others leave out the shadow map
/// (`NoShadows`), the multisampled framebuffer (`NoMultisample`) or both
/// (`Fast`), which on the software renderer (llvmpipe) are most of a small
/// frame's time (env/dmc/NOTES.md). Their pixels differ from dm_control's:
/// no shadows, hard edges (`drive bench render` measures the speed and the
/// difference).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RenderQuality {
    #[default]
    Exact,
    NoShadows,
    NoMultisample,
    Fast,
}

impl RenderQuality {
    /// Every quality, `Exact` first.
    pub const ALL: [RenderQuality; 4] = [
        RenderQuality::Exact,
        RenderQuality::NoShadows,
        RenderQuality::NoMultisample,
        RenderQuality::Fast,
    ];

    /// Parses a name of [`RenderQuality::name`].
    pub fn parse(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|q| q.name() == name)
            .ok_or_else(|| anyhow!("render quality must be \"exact\" (dm_control's pixels), \"fast\" (no shadows, no multisampling), \"no_shadows\" or \"no_multisample\", got \"{name}\""))
    }

    pub fn name(self) -> &'static str {
        match self {
            RenderQuality::Exact => "exact",
            RenderQuality::NoShadows => "no_shadows",
            RenderQuality::NoMultisample => "no_multisample",
            RenderQuality::Fast => "fast",
        }
    }

    /// Whether frames are drawn with the model's shadow map.
    fn shadows(self) -> bool {
        matches!(self, RenderQuality::Exact | RenderQuality::NoMultisample)
    }

    /// Whether frames are drawn multisampled (the model's `offsamples`).
    fn multisample(self) -> bool {
        matches!(self, RenderQuality::Exact | RenderQuality::NoShadows)
    }
}

/// An offscreen renderer of one fixed size for one model.
///
/// An EGL context stays current on the thread that created it, so the
/// renderer is only ever used and freed there: [`Renderer::usable_here`]
/// tells the owner to build a new one after a move to another thread, and
/// a renderer dropped elsewhere is leaked rather than freed through
/// whatever context that thread has current.
pub struct Renderer {
    inner: std::mem::ManuallyDrop<MjRenderer>,
    owner: std::thread::ThreadId,
    width: usize,
    height: usize,
}

// SAFETY: the GL context inside `MjRenderer` is touched only on the thread
// that created it (`owner`): `render` refuses other threads and `drop`
// leaks instead of freeing there. Moving the handle itself is harmless.
unsafe impl Send for Renderer {}

impl Drop for Renderer {
    fn drop(&mut self) {
        if std::thread::current().id() == self.owner {
            // SAFETY: dropped exactly once, here.
            unsafe { std::mem::ManuallyDrop::drop(&mut self.inner) };
        }
    }
}

impl Renderer {
    /// A `width` x `height` renderer. The size must fit the model's
    /// offscreen buffer (`<global offwidth offheight>`, 640x480 by default).
    pub fn new(
        physics: &mut Physics,
        width: usize,
        height: usize,
        quality: RenderQuality,
    ) -> Result<Self> {
        prepare_headless_egl();
        let vis = &physics.model().vis().global;
        let (max_w, max_h) = (vis.offwidth as usize, vis.offheight as usize);
        if width == 0 || height == 0 || width > max_w || height > max_h {
            anyhow::bail!(
                "render size {width}x{height} is outside the model's offscreen buffer 1..={max_w}x1..={max_h}"
            );
        }
        // The offscreen framebuffer only needs the frame's size: MuJoCo
        // clears and resolves the whole buffer each frame, so the model's
        // 640x480 (x4 samples) default costs far more than the 64x64 frame.
        // The frame is drawn in the same viewport with the same samples, so
        // its pixels do not change (the parity tests check this).
        let fit = std::env::var_os("DRIVE_RENDER_FULL_OFFSCREEN").is_none();
        let saved = (max_w as i32, max_h as i32);
        // SAFETY: value edits of rendering-only fields, restored below; the
        // rendering context reads them once, when it is made.
        let quality_saved = unsafe {
            let q = &mut physics.model_mut().vis_mut().quality;
            let saved = (q.shadowsize, q.offsamples);
            // Without a shadow framebuffer MuJoCo draws no shadows; without
            // samples it draws into a plain framebuffer.
            if !quality.shadows() {
                q.shadowsize = 0;
            }
            if !quality.multisample() {
                q.offsamples = 0;
            }
            saved
        };
        if fit {
            // SAFETY: a value edit of two rendering-only fields, restored below.
            let global = unsafe { &mut physics.model_mut().vis_mut().global };
            global.offwidth = width as i32;
            global.offheight = height as i32;
        }
        let built = MjRenderer::builder()
            .width(width as u32)
            .height(height as u32)
            .build(physics.model());
        if fit {
            // SAFETY: as above.
            let global = unsafe { &mut physics.model_mut().vis_mut().global };
            (global.offwidth, global.offheight) = saved;
        }
        // SAFETY: as above.
        unsafe {
            let q = &mut physics.model_mut().vis_mut().quality;
            (q.shadowsize, q.offsamples) = quality_saved;
        }
        let inner = built.map_err(|e| anyhow!("{e:?}")).context(
            "creating a headless EGL renderer (needs libEGL + Mesa; see tools/setup.sh)",
        )?;
        Ok(Renderer {
            inner: std::mem::ManuallyDrop::new(inner),
            owner: std::thread::current().id(),
            width,
            height,
        })
    }

    /// Whether this renderer may be used on the calling thread.
    pub fn usable_here(&self) -> bool {
        std::thread::current().id() == self.owner
    }

    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Renders the current state from `camera` (a fixed camera id, or -1
    /// for the free camera) into an RGB frame, row 0 at the top.
    pub fn render(&mut self, physics: &mut Physics, camera: i64) -> Result<Frame> {
        if !self.usable_here() {
            anyhow::bail!("a renderer is bound to the thread that created it");
        }
        let ncam = physics.model().ffi().ncam;
        let cam = if camera == -1 {
            MjvCamera::new_free(physics.model())
        } else if (0..ncam).contains(&camera) {
            MjvCamera::new_fixed(camera as usize)
        } else {
            anyhow::bail!("camera {camera} does not exist: the model has cameras 0..{ncam} (or -1 for the free camera)");
        };
        self.inner.set_camera(cam);
        self.inner
            .sync_data(physics.data_mut())
            .map_err(|e| anyhow!("{e:?}"))
            .context("updating the scene")?;
        self.inner
            .render()
            .map_err(|e| anyhow!("{e:?}"))
            .context("rendering a frame")?;
        let rgb = self
            .inner
            .rgb_flat()
            .ok_or_else(|| anyhow!("the renderer has RGB output disabled"))?
            .to_vec();
        Ok(Frame {
            width: self.width,
            height: self.height,
            rgb,
        })
    }
}

impl Frame {
    /// Writes the frame as a PNG file.
    pub fn save_png(&self, path: &std::path::Path) -> Result<()> {
        image::save_buffer(
            path,
            &self.rgb,
            self.width as u32,
            self.height as u32,
            image::ExtendedColorType::Rgb8,
        )
        .with_context(|| format!("writing frame to {}", path.display()))
    }

    /// Reads an RGB PNG file.
    pub fn load_png(path: &std::path::Path) -> Result<Frame> {
        let img = image::open(path)
            .with_context(|| format!("reading frame {}", path.display()))?
            .to_rgb8();
        Ok(Frame {
            width: img.width() as usize,
            height: img.height() as usize,
            rgb: img.into_raw(),
        })
    }
}
