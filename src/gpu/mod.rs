//! Vulkan through ash: context, memory, shaders and passes.
