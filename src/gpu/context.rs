//! The Vulkan instance, the chosen device, its queue and memory allocator.
//!
//! odah is headless: no surface, no swapchain. One compute+graphics queue is
//! enough for batched passes; everything recorded for a batch goes into one
//! command buffer and is submitted once.

use crate::{Error, Result};
use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};
use std::ffi::{c_void, CStr};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// What the user needs to do when no Vulkan driver can be loaded or no device is found.
pub const INSTALL_HINT: &str = "no Vulkan driver found. On Debian/Ubuntu install the loader and \
Mesa's software driver with:  apt-get install libvulkan1 mesa-vulkan-drivers  (and a GPU vendor \
driver for hardware acceleration)";

/// Which device to use, as given by `--device` or `ODAH_DEVICE`.
#[derive(Debug, Clone, Default)]
pub enum DeviceChoice {
    /// Discrete GPU, else integrated, else virtual, else CPU (lavapipe).
    #[default]
    Auto,
    /// The n-th device as listed by `odah devices`.
    Index(usize),
    /// The first device whose name contains this text (case-insensitive).
    Name(String),
}

impl DeviceChoice {
    /// Parses `--device` / `ODAH_DEVICE`: a number selects by index, anything else by name.
    pub fn parse(s: &str) -> DeviceChoice {
        let s = s.trim();
        if s.is_empty() || s.eq_ignore_ascii_case("auto") {
            DeviceChoice::Auto
        } else if let Ok(i) = s.parse() {
            DeviceChoice::Index(i)
        } else {
            DeviceChoice::Name(s.to_string())
        }
    }

    /// `explicit` if given, else `ODAH_DEVICE`, else automatic.
    pub fn from_env_or(explicit: Option<&str>) -> DeviceChoice {
        match explicit {
            Some(s) => DeviceChoice::parse(s),
            None => std::env::var("ODAH_DEVICE")
                .map(|s| DeviceChoice::parse(&s))
                .unwrap_or_default(),
        }
    }
}

/// Options for creating a [`Context`].
#[derive(Debug, Clone, Default)]
pub struct ContextOptions {
    /// Device selection.
    pub device: DeviceChoice,
    /// Enable VK_LAYER_KHRONOS_validation and count its errors. Tests do, so a
    /// validation error fails them; `ODAH_VALIDATION=1` turns it on anywhere.
    pub validation: bool,
    /// Refuse a software (CPU) driver: on a GPU node lavapipe is a
    /// misconfiguration that would render some 100× slower, not a fallback.
    pub require_gpu: bool,
}

/// A physical device as `odah devices` lists it.
#[derive(Debug, Clone)]
pub struct DeviceInfo {
    /// Position in the driver's enumeration (what `--device INDEX` selects).
    pub index: usize,
    /// Driver-reported name, e.g. `llvmpipe (LLVM 15.0.6, 256 bits)`.
    pub name: String,
    /// discrete / integrated / virtual / cpu / other.
    pub kind: &'static str,
    /// Vulkan version the device supports, as major.minor.patch.
    pub api_version: String,
    /// Whether odah can use it (Vulkan ≥ 1.2 with a compute queue).
    pub usable: bool,
}

fn kind_name(t: vk::PhysicalDeviceType) -> &'static str {
    match t {
        vk::PhysicalDeviceType::DISCRETE_GPU => "discrete",
        vk::PhysicalDeviceType::INTEGRATED_GPU => "integrated",
        vk::PhysicalDeviceType::VIRTUAL_GPU => "virtual",
        vk::PhysicalDeviceType::CPU => "cpu",
        _ => "other",
    }
}

fn kind_rank(t: vk::PhysicalDeviceType) -> u32 {
    match t {
        vk::PhysicalDeviceType::DISCRETE_GPU => 4,
        vk::PhysicalDeviceType::INTEGRATED_GPU => 3,
        vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
        vk::PhysicalDeviceType::CPU => 1,
        _ => 0,
    }
}

/// The allocator, shared by the context and every buffer made from it.
pub type SharedAllocator = Arc<Mutex<Option<Allocator>>>;

/// Returns an allocation to a shared allocator (a no-op once it is released).
pub fn free_allocation(allocator: &SharedAllocator, a: gpu_allocator::vulkan::Allocation) {
    if let Ok(mut g) = allocator.lock() {
        if let Some(al) = g.as_mut() {
            let _ = al.free(a);
        }
    }
}

/// A known fault of Mesa's lavapipe that would make odah's results wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LavapipeDefect {
    /// Before Mesa 25.0, with 128-bit vectors (hosts without AVX, ARM/NEON,
    /// or `LP_NATIVE_VECTOR_WIDTH=128`): rasterising now and then writes
    /// past a heap buffer, at any sample count, so an image gets holes or
    /// the process dies. Measured on 22.3.6; 25.0.7 renders those bytes as
    /// 22.3.6 does with 256-bit vectors. Compute passes are not affected.
    Raster128,
    /// Mesa 25.0 and later with 256-bit vectors: texel-buffer fetches on
    /// gallivm's AoS sampling path return wrong values, so the FK and
    /// skinning passes come out metres off the f64 reference (measured on
    /// 25.0.7). `GALLIVM_PERF=no_aos_sampling`, read when the driver loads,
    /// takes the other path: then every result is the bytes of 22.3.6.
    Compute256,
}

impl LavapipeDefect {
    /// What is wrong and what to do, for an error message.
    pub fn explain(self, name: &str, driver_info: &str) -> String {
        let driver = if driver_info.is_empty() {
            "driver version unknown"
        } else {
            driver_info
        };
        match self {
            LavapipeDefect::Raster128 => format!(
                "{name} ({driver}) corrupts or crashes while rasterising with 128-bit vectors; install \
                 Mesa 25.0.7 or newer (Debian: mesa-vulkan-drivers from bookworm-backports, or Debian 13) \
                 or set ODAH_TRY_LAVAPIPE=1 to render anyway"
            ),
            LavapipeDefect::Compute256 => format!(
                "{name} ({driver}) fetches texel buffers wrongly with 256-bit vectors, which puts odah's FK \
                 and skinning passes metres off; run with GALLIVM_PERF=no_aos_sampling in the environment \
                 (the same results as Mesa 22.3), or LP_NATIVE_VECTOR_WIDTH=128, or set ODAH_TRY_LAVAPIPE=1 \
                 to run anyway"
            ),
        }
    }
}

/// Which known lavapipe fault, if any, a device has, from its name (which
/// carries lavapipe's vector width), its driver's version text, its type
/// and the `GALLIVM_PERF` flags the driver was loaded with. Mesa versions
/// that were not measured are treated as affected on the side of the
/// measured ones. `ODAH_TRY_LAVAPIPE=1` lets odah run anyway.
pub fn lavapipe_defect(
    name: &str,
    driver_info: &str,
    kind: vk::PhysicalDeviceType,
    gallivm_perf: &str,
) -> Option<LavapipeDefect> {
    if kind != vk::PhysicalDeviceType::CPU || !name.starts_with("llvmpipe") {
        return None;
    }
    let mesa_major = driver_info
        .strip_prefix("Mesa ")
        .and_then(|v| v.split('.').next())
        .and_then(|m| m.parse::<u32>().ok());
    if name.contains(", 128 bits)") && mesa_major.is_none_or(|m| m < 25) {
        return Some(LavapipeDefect::Raster128);
    }
    let off_aos = gallivm_perf
        .split(',')
        .any(|f| matches!(f.trim(), "no_aos_sampling" | "nopt"));
    if name.contains(", 256 bits)") && mesa_major.is_some_and(|m| m >= 25) && !off_aos {
        return Some(LavapipeDefect::Compute256);
    }
    None
}

/// The `GALLIVM_PERF` flags lavapipe reads when it loads.
pub fn gallivm_perf() -> String {
    std::env::var("GALLIVM_PERF").unwrap_or_default()
}

/// Whether the user asked to run on a device with a known lavapipe fault.
pub fn trying_lavapipe_anyway() -> bool {
    std::env::var_os("ODAH_TRY_LAVAPIPE").is_some_and(|v| v == "1")
}

/// The live Vulkan state every pass is recorded against.
pub struct Context {
    /// Kept alive: the loaded Vulkan library.
    pub entry: ash::Entry,
    /// The instance.
    pub instance: ash::Instance,
    /// The chosen physical device.
    pub physical_device: vk::PhysicalDevice,
    /// The logical device.
    pub device: ash::Device,
    /// The queue all work is submitted to.
    pub queue: vk::Queue,
    /// Its family index.
    pub queue_family: u32,
    /// Device properties (limits, timestamp period, name).
    pub properties: vk::PhysicalDeviceProperties,
    /// Whether timestamp queries work on the queue (per-pass GPU times).
    pub timestamps: bool,
    /// Whether dynamic rendering (Vulkan 1.3) is enabled: the raster passes use it.
    pub dynamic_rendering: bool,
    /// Whether shaders may use 64-bit integers (`shaderInt64`), which the FK
    /// and IK passes use to move a vec4 as two words.
    pub int64: bool,
    /// Whether fragment shaders may read `gl_PrimitiveID` (the
    /// `geometryShader` feature): a body's own texture coordinates per face
    /// corner are looked up by it (glsl/body_shade.glsl, TEXTURED).
    pub primitive_id: bool,
    /// Invocations per subgroup (8 on lavapipe with AVX, 32 on NVIDIA).
    pub subgroup_size: u32,
    /// Whether compute shaders may use subgroup shuffles, with which the
    /// skinning pass hands pose features from the lanes that fetched them to
    /// every lane.
    pub subgroup_shuffle: bool,
    /// The driver's own version text (e.g. `Mesa 22.3.6 (LLVM 15.0.6)`),
    /// empty when the driver gives none.
    pub driver_info: String,
    /// All device memory comes from here; buffers hold a share so they can free
    /// themselves on drop. `None` once the context is torn down.
    pub allocator: SharedAllocator,
    /// Pool for the per-batch command buffers.
    pub command_pool: vk::CommandPool,
    /// The one command buffer and fence every batch reuses (made on first use).
    batch: Mutex<Option<(vk::CommandBuffer, vk::Fence)>>,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    /// Counted by the debug callback, which holds a raw pointer to it: the Arc
    /// keeps the counter at one address for the context's lifetime.
    validation_errors: Arc<AtomicUsize>,
}

unsafe extern "system" fn debug_callback(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR)
        || severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::WARNING)
    {
        let msg = if data.is_null() || (*data).p_message.is_null() {
            "(no message)".into()
        } else {
            CStr::from_ptr((*data).p_message).to_string_lossy()
        };
        let short: String = msg.chars().take(600).collect();
        eprintln!("[vulkan validation] {short}");
        if !user.is_null() {
            (*(user as *const AtomicUsize)).fetch_add(1, Ordering::SeqCst);
        }
    }
    vk::FALSE
}

fn load_entry() -> Result<ash::Entry> {
    unsafe { ash::Entry::load() }.map_err(|e| Error::Gpu(format!("{INSTALL_HINT} ({e})")))
}

/// The API version odah asks for: 1.3 where the loader has it (dynamic rendering,
/// synchronization2), else 1.2, the minimum.
fn instance_api(entry: &ash::Entry) -> u32 {
    match unsafe { entry.try_enumerate_instance_version() } {
        Ok(Some(v)) if v >= vk::API_VERSION_1_3 => vk::API_VERSION_1_3,
        _ => vk::API_VERSION_1_2,
    }
}

fn create_instance(entry: &ash::Entry, validation: bool) -> Result<(ash::Instance, bool)> {
    let app = vk::ApplicationInfo::default()
        .application_name(c"odah")
        .engine_name(c"odah")
        .api_version(instance_api(entry));
    let layer = c"VK_LAYER_KHRONOS_validation";
    let have_layer = validation
        && unsafe { entry.enumerate_instance_layer_properties() }
            .unwrap_or_default()
            .iter()
            .any(|l| l.layer_name_as_c_str().map(|n| n == layer).unwrap_or(false));
    if validation && !have_layer {
        return Err(Error::Gpu(
            "validation requested but VK_LAYER_KHRONOS_validation is not installed \
             (apt-get install vulkan-validationlayers)"
                .into(),
        ));
    }
    let layers = [layer.as_ptr()];
    let exts = [ash::ext::debug_utils::NAME.as_ptr()];
    let mut info = vk::InstanceCreateInfo::default().application_info(&app);
    if have_layer {
        info = info.enabled_layer_names(&layers).enabled_extension_names(&exts);
    }
    let instance = unsafe { entry.create_instance(&info, None) }.map_err(|e| match e {
        vk::Result::ERROR_INCOMPATIBLE_DRIVER => Error::Gpu(INSTALL_HINT.into()),
        e => Error::Gpu(format!("vkCreateInstance failed: {e}")),
    })?;
    Ok((instance, have_layer))
}

fn describe(instance: &ash::Instance, pd: vk::PhysicalDevice, index: usize) -> DeviceInfo {
    let p = unsafe { instance.get_physical_device_properties(pd) };
    let name = p
        .device_name_as_c_str()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let v = p.api_version;
    let has_compute = unsafe { instance.get_physical_device_queue_family_properties(pd) }
        .iter()
        .any(|q| {
            q.queue_flags
                .contains(vk::QueueFlags::COMPUTE | vk::QueueFlags::GRAPHICS)
        });
    DeviceInfo {
        index,
        name,
        kind: kind_name(p.device_type),
        api_version: format!(
            "{}.{}.{}",
            vk::api_version_major(v),
            vk::api_version_minor(v),
            vk::api_version_patch(v)
        ),
        usable: has_compute && v >= vk::API_VERSION_1_2,
    }
}

/// Why a `--require-gpu` run stops on a CPU driver, and what usually causes it
/// on a GPU node: the vendor's Vulkan driver is not visible to the process.
fn require_gpu_refusal(index: usize, name: &str, listing: &str) -> String {
    format!(
        "--require-gpu / ODAH_REQUIRE_GPU: device {index} ({name}) is a software (CPU) Vulkan driver, \
         not a GPU. The vendor's Vulkan driver is not visible here: in a container with the NVIDIA \
         container toolkit, set NVIDIA_DRIVER_CAPABILITIES to include graphics (e.g. \
         compute,graphics,utility) so that its Vulkan ICD is mounted; under Apptainer pass --nv; \
         check with `vulkaninfo --summary` or `odah devices`. Available devices:\n{listing}"
    )
}

/// Lists the Vulkan devices present (for `odah devices`).
pub fn list_devices() -> Result<Vec<DeviceInfo>> {
    let entry = load_entry()?;
    let (instance, _) = create_instance(&entry, false)?;
    let pds = unsafe { instance.enumerate_physical_devices() }.unwrap_or_default();
    let out = pds
        .iter()
        .enumerate()
        .map(|(i, &pd)| describe(&instance, pd, i))
        .collect();
    unsafe { instance.destroy_instance(None) };
    Ok(out)
}

impl Context {
    /// Creates the instance and device. Fails with an install hint when there is
    /// no driver, and names the available devices when a `--device` matches none.
    pub fn new(opts: &ContextOptions) -> Result<Context> {
        let validation = opts.validation || std::env::var("ODAH_VALIDATION").is_ok_and(|v| v == "1");
        let entry = load_entry()?;
        let (instance, have_layer) = create_instance(&entry, validation)?;
        let validation_errors = Arc::new(AtomicUsize::new(0));
        let debug = if have_layer {
            let du = ash::ext::debug_utils::Instance::new(&entry, &instance);
            let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
                .message_severity(
                    vk::DebugUtilsMessageSeverityFlagsEXT::ERROR | vk::DebugUtilsMessageSeverityFlagsEXT::WARNING,
                )
                .message_type(
                    vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                        | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                        | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
                )
                .pfn_user_callback(Some(debug_callback))
                .user_data(Arc::as_ptr(&validation_errors) as *mut c_void);
            let m = unsafe { du.create_debug_utils_messenger(&info, None) }
                .map_err(|e| Error::Gpu(format!("debug messenger: {e}")))?;
            Some((du, m))
        } else {
            None
        };
        let pds = unsafe { instance.enumerate_physical_devices() }.unwrap_or_default();
        let infos: Vec<DeviceInfo> = pds
            .iter()
            .enumerate()
            .map(|(i, &pd)| describe(&instance, pd, i))
            .collect();
        let listing = || {
            infos
                .iter()
                .map(|d| format!("  {}: {} ({}, Vulkan {})", d.index, d.name, d.kind, d.api_version))
                .collect::<Vec<_>>()
                .join("\n")
        };
        if pds.is_empty() {
            return Err(Error::Gpu(INSTALL_HINT.into()));
        }
        let chosen = match &opts.device {
            DeviceChoice::Auto => (0..pds.len()).filter(|&i| infos[i].usable).max_by_key(|&i| {
                let p = unsafe { instance.get_physical_device_properties(pds[i]) };
                (kind_rank(p.device_type), std::cmp::Reverse(i))
            }),
            DeviceChoice::Index(i) => Some(*i).filter(|&i| i < pds.len()),
            DeviceChoice::Name(n) => {
                let n = n.to_lowercase();
                (0..pds.len()).find(|&i| infos[i].name.to_lowercase().contains(&n))
            }
        };
        let Some(ci) = chosen else {
            return Err(Error::Gpu(format!(
                "no Vulkan device matches --device / ODAH_DEVICE {}; available devices:\n{}",
                match &opts.device {
                    DeviceChoice::Index(i) => format!("index {i}"),
                    DeviceChoice::Name(n) => format!("'{n}'"),
                    DeviceChoice::Auto => "(automatic)".into(),
                },
                listing()
            )));
        };
        if !infos[ci].usable {
            return Err(Error::Gpu(format!(
                "device {} ({}) lacks Vulkan 1.2 or a compute+graphics queue; available devices:\n{}",
                ci,
                infos[ci].name,
                listing()
            )));
        }
        let pd = pds[ci];
        let properties = unsafe { instance.get_physical_device_properties(pd) };
        if opts.require_gpu && properties.device_type == vk::PhysicalDeviceType::CPU {
            return Err(Error::Gpu(require_gpu_refusal(ci, &infos[ci].name, &listing())));
        }
        let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
        let mut driver = vk::PhysicalDeviceDriverProperties::default();
        {
            let mut p2 = vk::PhysicalDeviceProperties2::default()
                .push_next(&mut subgroup)
                .push_next(&mut driver);
            unsafe { instance.get_physical_device_properties2(pd, &mut p2) };
        }
        let driver_info = driver
            .driver_info_as_c_str()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        if lavapipe_defect(&infos[ci].name, &driver_info, properties.device_type, &gallivm_perf())
            == Some(LavapipeDefect::Compute256)
            && !trying_lavapipe_anyway()
        {
            return Err(Error::Gpu(
                LavapipeDefect::Compute256.explain(&infos[ci].name, &driver_info),
            ));
        }
        let subgroup_shuffle = subgroup.supported_stages.contains(vk::ShaderStageFlags::COMPUTE)
            && subgroup
                .supported_operations
                .contains(vk::SubgroupFeatureFlags::SHUFFLE);
        let use13 = properties.api_version >= vk::API_VERSION_1_3 && instance_api(&entry) >= vk::API_VERSION_1_3;
        let qfs = unsafe { instance.get_physical_device_queue_family_properties(pd) };
        let (qf, qprops) = qfs
            .iter()
            .enumerate()
            .find(|(_, q)| {
                q.queue_flags
                    .contains(vk::QueueFlags::COMPUTE | vk::QueueFlags::GRAPHICS)
            })
            .map(|(i, q)| (i as u32, *q))
            .ok_or_else(|| Error::Gpu("no compute+graphics queue".into()))?;
        let prio = [1.0f32];
        let qinfo = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(qf)
            .queue_priorities(&prio)];
        let mut f12 = vk::PhysicalDeviceVulkan12Features::default();
        let mut f13_avail = vk::PhysicalDeviceVulkan13Features::default();
        let mut feats2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut f13_avail);
        unsafe { instance.get_physical_device_features2(pd, &mut feats2) };
        // 64-bit integers let a pass move a vec4 as two words (glsl/skeleton_fk.comp).
        let int64 = feats2.features.shader_int64 == vk::TRUE;
        let primitive_id = feats2.features.geometry_shader == vk::TRUE;
        let mut f13 = vk::PhysicalDeviceVulkan13Features::default();
        if use13 {
            f13 = f13
                .dynamic_rendering(f13_avail.dynamic_rendering == vk::TRUE)
                .synchronization2(f13_avail.synchronization2 == vk::TRUE);
        }
        f12 = f12.scalar_block_layout(true).host_query_reset(true);
        let base = vk::PhysicalDeviceFeatures::default()
            .shader_int64(int64)
            .geometry_shader(primitive_id);
        let mut dinfo = vk::DeviceCreateInfo::default()
            .queue_create_infos(&qinfo)
            .enabled_features(&base)
            .push_next(&mut f12);
        if use13 {
            dinfo = dinfo.push_next(&mut f13);
        }
        let device = unsafe { instance.create_device(pd, &dinfo, None) }
            .map_err(|e| Error::Gpu(format!("vkCreateDevice on {}: {e}", infos[ci].name)))?;
        let queue = unsafe { device.get_device_queue(qf, 0) };
        let allocator = Allocator::new(&AllocatorCreateDesc {
            instance: instance.clone(),
            device: device.clone(),
            physical_device: pd,
            debug_settings: Default::default(),
            buffer_device_address: false,
            allocation_sizes: Default::default(),
        })
        .map_err(|e| Error::Gpu(format!("memory allocator: {e}")))?;
        let command_pool = unsafe {
            device.create_command_pool(
                &vk::CommandPoolCreateInfo::default()
                    .queue_family_index(qf)
                    .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER),
                None,
            )
        }
        .map_err(|e| Error::Gpu(format!("command pool: {e}")))?;
        Ok(Context {
            entry,
            instance,
            physical_device: pd,
            device,
            queue,
            queue_family: qf,
            properties,
            timestamps: qprops.timestamp_valid_bits > 0 && properties.limits.timestamp_period > 0.0,
            dynamic_rendering: use13 && f13_avail.dynamic_rendering == vk::TRUE,
            int64,
            primitive_id,
            subgroup_size: subgroup.subgroup_size.max(1),
            subgroup_shuffle,
            driver_info,
            allocator: Arc::new(Mutex::new(Some(allocator))),
            command_pool,
            batch: Mutex::new(None),
            debug,
            validation_errors,
        })
    }

    /// Memory for a buffer or image from the shared allocator. Buffers are
    /// `linear`; optimal-tiling images are not (the allocator keeps them apart).
    pub fn allocate(
        &self,
        name: &str,
        requirements: vk::MemoryRequirements,
        location: gpu_allocator::MemoryLocation,
        linear: bool,
    ) -> Result<gpu_allocator::vulkan::Allocation> {
        let mut g = self
            .allocator
            .lock()
            .map_err(|_| Error::Gpu("allocator poisoned".into()))?;
        g.as_mut()
            .ok_or_else(|| Error::Gpu("allocator already released".into()))?
            .allocate(&gpu_allocator::vulkan::AllocationCreateDesc {
                name,
                requirements,
                location,
                linear,
                allocation_scheme: gpu_allocator::vulkan::AllocationScheme::GpuAllocatorManaged,
            })
            .map_err(|e| Error::Gpu(format!("allocate '{name}' ({} bytes): {e}", requirements.size)))
    }

    /// Why rasterising on this device cannot be trusted, when it cannot
    /// (see [`lavapipe_defect`]).
    pub fn raster_defect(&self) -> Option<String> {
        let name = self.device_name();
        lavapipe_defect(&name, &self.driver_info, self.properties.device_type, &gallivm_perf())
            .filter(|d| *d == LavapipeDefect::Raster128)
            .map(|d| d.explain(&name, &self.driver_info))
    }

    /// The device's name as the driver reports it.
    pub fn device_name(&self) -> String {
        self.properties
            .device_name_as_c_str()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    }

    /// Whether the validation layer is active on this context.
    pub fn validation_enabled(&self) -> bool {
        self.debug.is_some()
    }

    /// How many validation errors or warnings the layer reported so far.
    pub fn validation_errors(&self) -> usize {
        self.validation_errors.load(Ordering::SeqCst)
    }

    /// Records commands with `record`, submits them once and waits for completion.
    /// One call is one batch: the whole batch's passes go into one command buffer.
    /// The command buffer and fence are made once and reused, so a small batch
    /// pays only for recording and the submit itself. The batch ends with a
    /// barrier to host reads, so its results can be read back directly.
    pub fn submit_and_wait(&self, record: impl FnOnce(vk::CommandBuffer)) -> Result<()> {
        let d = &self.device;
        let gpu = |what: &str, e: vk::Result| Error::Gpu(format!("{what}: {e}"));
        let mut slot = self
            .batch
            .lock()
            .map_err(|_| Error::Gpu("batch command buffer poisoned".into()))?;
        let (cb, fence) = match *slot {
            Some(pair) => pair,
            None => {
                let cb = unsafe {
                    d.allocate_command_buffers(
                        &vk::CommandBufferAllocateInfo::default()
                            .command_pool(self.command_pool)
                            .level(vk::CommandBufferLevel::PRIMARY)
                            .command_buffer_count(1),
                    )
                }
                .map_err(|e| gpu("allocate command buffer", e))?[0];
                let fence = unsafe { d.create_fence(&vk::FenceCreateInfo::default(), None) }
                    .map_err(|e| gpu("create fence", e))?;
                *slot = Some((cb, fence));
                (cb, fence)
            }
        };
        unsafe {
            d.reset_command_buffer(cb, vk::CommandBufferResetFlags::empty())
                .map_err(|e| gpu("reset command buffer", e))?;
            d.reset_fences(&[fence]).map_err(|e| gpu("reset fence", e))?;
            d.begin_command_buffer(
                cb,
                &vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
            )
            .map_err(|e| gpu("begin command buffer", e))?;
            record(cb);
            // Every batch ends visible to host reads after the fence (readbacks
            // of its results need it; Vulkan's fence alone does not).
            super::host_read_barrier(self, cb);
            d.end_command_buffer(cb).map_err(|e| gpu("end command buffer", e))?;
            let cbs = [cb];
            let submit = [vk::SubmitInfo::default().command_buffers(&cbs)];
            d.queue_submit(self.queue, &submit, fence)
                .map_err(|e| gpu("queue submit", e))?;
            d.wait_for_fences(&[fence], true, u64::MAX)
                .map_err(|e| gpu("wait for fence", e))
        }
    }
}

impl Drop for Context {
    fn drop(&mut self) {
        unsafe {
            let _ = self.device.device_wait_idle();
            // The allocator must release its memory blocks before the device goes.
            drop(self.allocator.lock().map(|mut a| a.take()));
            if let Ok(Some((cb, fence))) = self.batch.lock().map(|mut b| b.take()) {
                self.device.destroy_fence(fence, None);
                self.device.free_command_buffers(self.command_pool, &[cb]);
            }
            self.device.destroy_command_pool(self.command_pool, None);
            self.device.destroy_device(None);
            if let Some((du, m)) = self.debug.take() {
                du.destroy_debug_utils_messenger(m, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_lavapipe_faults_are_told_apart_by_width_and_mesa_version() {
        let cpu = vk::PhysicalDeviceType::CPU;
        let lp = |bits: u32| format!("llvmpipe (LLVM 15.0.6, {bits} bits)");
        let d = |bits: u32, info: &str| lavapipe_defect(&lp(bits), info, cpu, "");
        assert_eq!(d(128, "Mesa 22.3.6 (LLVM 15.0.6)"), Some(LavapipeDefect::Raster128));
        assert_eq!(d(128, ""), Some(LavapipeDefect::Raster128), "unknown version: affected");
        assert_eq!(d(128, "Mesa 25.0.7-2~bpo12+1 (LLVM 15.0.6)"), None);
        assert_eq!(d(256, "Mesa 22.3.6 (LLVM 15.0.6)"), None);
        assert_eq!(d(256, "Mesa 25.0.7 (LLVM 15.0.6)"), Some(LavapipeDefect::Compute256));
        assert_eq!(
            d(256, ""),
            None,
            "unknown version at 256 bits: the measured 22.3 behaviour"
        );
        let gpu = vk::PhysicalDeviceType::DISCRETE_GPU;
        assert_eq!(lavapipe_defect("NVIDIA H100", "Mesa 25.0.7", gpu, ""), None);
        assert_eq!(lavapipe_defect(&lp(128), "Mesa 22.3.6", gpu, ""), None);
    }
}
