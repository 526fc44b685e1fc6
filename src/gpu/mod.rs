//! Vulkan through ash: context, memory, shaders, pipelines, images and timing.
//!
//! Data stays on the device between passes; the host sees only inputs, the
//! small results it asked for, and final outputs.

pub mod buffer;
pub mod context;
pub mod descriptor;
pub mod graphics;
pub mod image;
pub mod pipeline;
pub mod shaders;
pub mod timing;

pub use buffer::Buffer;
pub use context::{Context, ContextOptions, DeviceChoice};
pub use descriptor::{Descriptor, DescriptorSet, Sampler, SetLayout};
pub use graphics::{Blend, DepthTest, GraphicsDesc, GraphicsPipeline};
pub use image::Image;
pub(crate) use pipeline::host_read_barrier;
pub use pipeline::{compute_barrier, Bind, ComputePipeline, PipelineLayout, ShaderModule, TexelView};
pub use timing::Timer;
