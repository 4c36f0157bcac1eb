//! The 3D view on wgpu: a model's points or triangles drawn into a colour and a depth texture
//! of the view's size. The viewer shows that texture in its window; `--screenshot` and the
//! tests read it back. One pipeline per kind of model ([`Draw`]), sharing `scene.wgsl`.

use wgpu::util::DeviceExt;

use crate::camera::OrbitCamera;

/// Colour format of the view (plain 8-bit: the colours written are the colours shown).
pub const COLOUR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// The shader's `Camera` uniform.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct CameraUniform {
    view_proj: [[f32; 4]; 4],
    /// Eye position; w = 1 to light by the normals.
    eye: [f32; 4],
}

/// Position and normal, the shader's locations 0 and 1.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Vertex {
    position: [f32; 3],
    normal: [f32; 3],
}

/// A line segment drawn over everything: its ends (model frame) and its colour.
pub type Segment = ([f32; 3], [f32; 3], [u8; 4]);

/// How a model is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Draw {
    /// Points, depth-tested.
    Points,
    /// Indexed triangles, depth-tested.
    Triangles,
    /// Line segments (vertex pairs) over everything: guidance axes run inside the bone.
    Lines,
    /// Points lifted towards the eye (by the shader's `HIGHLIGHT_LIFT_MM`), so that a view's
    /// points show on the mesh fused from them (they lie on it to within the noise) yet stay
    /// hidden behind a tooth in front.
    Highlight,
}

/// The pipelines.
pub struct Renderer {
    points: wgpu::RenderPipeline,
    triangles: wgpu::RenderPipeline,
    lines: wgpu::RenderPipeline,
    highlight: wgpu::RenderPipeline,
    camera: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
}

/// A model's buffers on the device.
pub struct GpuModel {
    geometry: wgpu::Buffer,
    colours: wgpu::Buffer,
    indices: Option<wgpu::Buffer>,
    draw: Draw,
    vertices: u32,
    index_count: u32,
    /// Bytes of the buffers.
    pub bytes: u64,
}

/// A colour and depth target of one size.
pub struct Frame {
    colour: wgpu::Texture,
    depth: wgpu::Texture,
    /// Width, height in pixels.
    pub size: (u32, u32),
}

impl Frame {
    /// Targets of `width` × `height` pixels (at least 1 × 1).
    pub fn new(device: &wgpu::Device, width: u32, height: u32) -> Self {
        let size = (width.max(1), height.max(1));
        let texture = |format, usage, label| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d {
                    width: size.0,
                    height: size.1,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        use wgpu::TextureUsages as U;
        Self {
            colour: texture(
                COLOUR_FORMAT,
                U::RENDER_ATTACHMENT | U::TEXTURE_BINDING | U::COPY_SRC,
                "view colour",
            ),
            depth: texture(DEPTH_FORMAT, U::RENDER_ATTACHMENT, "view depth"),
            size,
        }
    }

    /// The colour target, to show or sample.
    pub fn colour_view(&self) -> wgpu::TextureView {
        self.colour.create_view(&Default::default())
    }

    /// The colour target read back as RGBA rows, top row first.
    pub fn read_rgba(&self, device: &wgpu::Device, queue: &wgpu::Queue) -> Result<Vec<u8>, String> {
        read_texture(device, queue, &self.colour, self.size)
    }
}

/// `texture` (RGBA8, `size`) read back as tightly packed rows, top row first.
pub fn read_texture(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    texture: &wgpu::Texture,
    (w, h): (u32, u32),
) -> Result<Vec<u8>, String> {
    let row =
        (4 * w).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    let staging = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("view read-back"),
        size: u64::from(row) * u64::from(h),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = device.create_command_encoder(&Default::default());
    encoder.copy_texture_to_buffer(
        texture.as_image_copy(),
        wgpu::TexelCopyBufferInfo {
            buffer: &staging,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(row),
                rows_per_image: Some(h),
            },
        },
        wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
    );
    queue.submit([encoder.finish()]);
    let slice = staging.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    device
        .poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| e.to_string())?;
    rx.recv()
        .map_err(|e| e.to_string())?
        .map_err(|e| e.to_string())?;
    let mapped = slice.get_mapped_range().map_err(|e| e.to_string())?;
    let mut out = Vec::with_capacity(4 * w as usize * h as usize);
    for y in 0..h as usize {
        let start = y * row as usize;
        out.extend_from_slice(&mapped[start..start + 4 * w as usize]);
    }
    drop(mapped);
    staging.unmap();
    Ok(out)
}

impl Renderer {
    /// Builds the pipelines on `device`.
    pub fn new(device: &wgpu::Device) -> Self {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("scene.wgsl"),
            source: wgpu::ShaderSource::Wgsl(include_str!("scene.wgsl").into()),
        });
        let camera = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("camera"),
            size: std::mem::size_of::<CameraUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("camera"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("camera"),
            layout: &layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: camera.as_entire_binding(),
            }],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scene"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let geometry_attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3];
        let colour_attributes = wgpu::vertex_attr_array![2 => Unorm8x4];
        let pipeline = |topology, label, entry: &str, on_top: bool| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(&pipeline_layout),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    buffers: &[
                        Some(wgpu::VertexBufferLayout {
                            array_stride: std::mem::size_of::<Vertex>() as u64,
                            step_mode: wgpu::VertexStepMode::Vertex,
                            attributes: &geometry_attributes,
                        }),
                        Some(wgpu::VertexBufferLayout {
                            array_stride: 4,
                            step_mode: wgpu::VertexStepMode::Vertex,
                            attributes: &colour_attributes,
                        }),
                    ],
                },
                fragment: Some(wgpu::FragmentState {
                    module: &shader,
                    entry_point: Some("fs_main"),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: COLOUR_FORMAT,
                        blend: None,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                primitive: wgpu::PrimitiveState {
                    topology,
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(!on_top),
                    depth_compare: Some(if on_top {
                        wgpu::CompareFunction::Always
                    } else {
                        wgpu::CompareFunction::Less
                    }),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                multiview_mask: None,
                cache: None,
            })
        };
        Self {
            points: pipeline(
                wgpu::PrimitiveTopology::PointList,
                "points",
                "vs_main",
                false,
            ),
            triangles: pipeline(
                wgpu::PrimitiveTopology::TriangleList,
                "triangles",
                "vs_main",
                false,
            ),
            lines: pipeline(wgpu::PrimitiveTopology::LineList, "lines", "vs_main", true),
            highlight: pipeline(
                wgpu::PrimitiveTopology::PointList,
                "highlight",
                "vs_lifted",
                false,
            ),
            camera,
            bind_group,
        }
    }

    /// Puts a model on the device: `normals` (zero where unknown) may be absent; one colour per
    /// vertex; `triangles` empty for points.
    pub fn upload(
        &self,
        device: &wgpu::Device,
        positions: &[[f32; 3]],
        normals: Option<&[[f32; 3]]>,
        colours: &[[u8; 4]],
        triangles: &[[u32; 3]],
    ) -> GpuModel {
        let geometry: Vec<Vertex> = positions
            .iter()
            .enumerate()
            .map(|(i, p)| Vertex {
                position: *p,
                normal: normals.and_then(|n| n.get(i)).copied().unwrap_or([0.0; 3]),
            })
            .collect();
        let buffer = |contents: &[u8], usage, label| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage,
            })
        };
        use wgpu::BufferUsages as U;
        let indices = (!triangles.is_empty())
            .then(|| buffer(bytemuck::cast_slice(triangles), U::INDEX, "indices"));
        let mut padded = colours.to_vec();
        padded.resize(
            positions.len(),
            crate::colour::rgba8(crate::colour::NO_VALUE),
        );
        GpuModel {
            geometry: buffer(bytemuck::cast_slice(&geometry), U::VERTEX, "geometry"),
            colours: buffer(
                bytemuck::cast_slice(&padded),
                U::VERTEX | U::COPY_DST,
                "colours",
            ),
            draw: if indices.is_some() {
                Draw::Triangles
            } else {
                Draw::Points
            },
            indices,
            vertices: positions.len() as u32,
            index_count: 3 * triangles.len() as u32,
            bytes: (std::mem::size_of::<Vertex>() * positions.len()
                + 4 * positions.len()
                + 12 * triangles.len()) as u64,
        }
    }

    /// Line segments drawn over everything, one colour each.
    pub fn upload_lines(&self, device: &wgpu::Device, segments: &[Segment]) -> GpuModel {
        let positions: Vec<[f32; 3]> = segments.iter().flat_map(|(a, b, _)| [*a, *b]).collect();
        let colours: Vec<[u8; 4]> = segments.iter().flat_map(|(_, _, c)| [*c, *c]).collect();
        GpuModel {
            draw: Draw::Lines,
            ..self.upload(device, &positions, None, &colours, &[])
        }
    }

    /// Points drawn in `colour` just in front of the surface they lie on (a selected view's).
    pub fn upload_highlight(
        &self,
        device: &wgpu::Device,
        positions: &[[f32; 3]],
        colour: [u8; 4],
    ) -> GpuModel {
        GpuModel {
            draw: Draw::Highlight,
            ..self.upload(device, positions, None, &vec![colour; positions.len()], &[])
        }
    }

    /// Replaces the model's colours (one per vertex).
    pub fn recolour(&self, queue: &wgpu::Queue, model: &GpuModel, colours: &[[u8; 4]]) {
        let n = colours.len().min(model.vertices as usize);
        queue.write_buffer(&model.colours, 0, bytemuck::cast_slice(&colours[..n]));
    }

    /// Draws `models` seen by `camera` into `frame`, on `background`; lit by the normals when
    /// `lit`.
    pub fn render(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        frame: &Frame,
        models: &[&GpuModel],
        (camera, lit): (&OrbitCamera, bool),
        background: [f64; 3],
    ) {
        let (w, h) = frame.size;
        let eye = camera.eye();
        let uniform = CameraUniform {
            view_proj: camera.view_projection(w as f32 / h as f32).into(),
            eye: [eye.x, eye.y, eye.z, if lit { 1.0 } else { 0.0 }],
        };
        queue.write_buffer(&self.camera, 0, bytemuck::bytes_of(&uniform));
        let colour_view = frame.colour_view();
        let depth_view = frame.depth.create_view(&Default::default());
        let mut encoder = device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("view"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &colour_view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color {
                            r: background[0],
                            g: background[1],
                            b: background[2],
                            a: 1.0,
                        }),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &depth_view,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_bind_group(0, &self.bind_group, &[]);
            for m in models {
                pass.set_vertex_buffer(0, m.geometry.slice(..));
                pass.set_vertex_buffer(1, m.colours.slice(..));
                match (&m.indices, m.draw) {
                    (Some(indices), _) => {
                        pass.set_pipeline(&self.triangles);
                        pass.set_index_buffer(indices.slice(..), wgpu::IndexFormat::Uint32);
                        pass.draw_indexed(0..m.index_count, 0, 0..1);
                    }
                    (None, draw) => {
                        pass.set_pipeline(match draw {
                            Draw::Lines => &self.lines,
                            Draw::Highlight => &self.highlight,
                            Draw::Points | Draw::Triangles => &self.points,
                        });
                        pass.draw(0..m.vertices, 0..1);
                    }
                }
            }
        }
        queue.submit([encoder.finish()]);
    }
}
