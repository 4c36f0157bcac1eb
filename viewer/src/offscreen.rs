//! The whole viewer rendered without a window: egui's passes run on a chosen screen size, its
//! output and the 3D view drawn by egui's own wgpu renderer into a texture, read back as RGBA.
//! `--screenshot` and the snapshot tests use it, so a machine without a display (CI's, with
//! Mesa's lavapipe) renders exactly what the window shows.

use arch3d_kernels::context::GpuContext;

use crate::app::{Gpu, Viewer};
use crate::render::{read_texture, COLOUR_FORMAT};

/// A device, egui's renderer on it, and an egui context.
pub struct Offscreen {
    gpu: GpuContext,
    egui: egui_wgpu::Renderer,
    ctx: egui::Context,
}

/// An RGBA image, rows top first.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// RGBA bytes.
    pub rgba: Vec<u8>,
}

impl Offscreen {
    /// On the best adapter there is, software (lavapipe) included.
    pub fn new() -> Result<Self, String> {
        let gpu = GpuContext::new(true)
            .map_err(|e| e.to_string())?
            .ok_or_else(|| {
                "no GPU adapter (install Mesa's lavapipe: mesa-vulkan-drivers)".to_string()
            })?;
        let egui = egui_wgpu::Renderer::new(&gpu.device, COLOUR_FORMAT, Default::default());
        let ctx = egui::Context::default();
        ctx.set_visuals(egui::Visuals::dark());
        Ok(Self { gpu, egui, ctx })
    }

    /// The adapter, in words.
    pub fn describe(&self) -> String {
        self.gpu.describe()
    }

    /// Runs `passes` egui passes of `viewer` on a `width` × `height` screen (egui lays some
    /// things out over two) and renders the last.
    pub fn render(
        &mut self,
        viewer: &mut Viewer,
        (width, height): (u32, u32),
        passes: usize,
    ) -> Result<Image, String> {
        let ppp = 1.0;
        let input = || egui::RawInput {
            screen_rect: Some(egui::Rect::from_min_size(
                egui::Pos2::ZERO,
                egui::vec2(width as f32 / ppp, height as f32 / ppp),
            )),
            ..Default::default()
        };
        let mut output = None;
        for _ in 0..passes.max(1) {
            let mut gpu = Gpu {
                device: &self.gpu.device,
                queue: &self.gpu.queue,
                egui: &mut self.egui,
            };
            let out = self.ctx.run_ui(input(), |ui| viewer.ui(ui, Some(&mut gpu)));
            for (id, deltas) in &out.textures_delta.set {
                for delta in deltas {
                    self.egui
                        .update_texture(&self.gpu.device, &self.gpu.queue, *id, delta);
                }
            }
            for id in &out.textures_delta.free {
                self.egui.free_texture(id);
            }
            output = Some(out);
        }
        let out = output.ok_or("no pass ran")?;
        let jobs = self.ctx.tessellate(out.shapes, out.pixels_per_point);
        let screen = egui_wgpu::ScreenDescriptor {
            size_in_pixels: [width, height],
            pixels_per_point: out.pixels_per_point,
        };
        let target = self.gpu.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("screenshot"),
            size: wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: COLOUR_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let view = target.create_view(&Default::default());
        let mut encoder = self.gpu.device.create_command_encoder(&Default::default());
        let extra = self.egui.update_buffers(
            &self.gpu.device,
            &self.gpu.queue,
            &mut encoder,
            &jobs,
            &screen,
        );
        {
            let pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("egui"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            let mut pass = pass.forget_lifetime();
            self.egui.render(&mut pass, &jobs, &screen);
        }
        self.gpu
            .queue
            .submit(extra.into_iter().chain([encoder.finish()]));
        let rgba = read_texture(&self.gpu.device, &self.gpu.queue, &target, (width, height))?;
        Ok(Image {
            width,
            height,
            rgba,
        })
    }
}

impl Image {
    /// Writes the image as PNG.
    pub fn write_png(&self, path: &std::path::Path) -> Result<(), String> {
        let file = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), self.width, self.height);
        encoder.set_color(png::ColorType::Rgba);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder
            .write_header()
            .map_err(|e| format!("{}: {e}", path.display()))?;
        writer
            .write_image_data(&self.rgba)
            .map_err(|e| format!("{}: {e}", path.display()))
    }
}
