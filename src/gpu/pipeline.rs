//! WGSL shaders, their reflection with naga, and the per-device pipeline cache.
//!
//! Bind-group layouts are reflected from the WGSL, so a shader is the one
//! place where its bindings are defined: binding 0 may be a uniform block,
//! every other binding is a storage buffer bound in declaration order.

use std::borrow::Cow;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use super::error::{GpuError, Result};
use super::kernel::EntryInfo;

/// Every WGSL file under `shaders/` as (path relative to `shaders/`, text),
/// embedded at build time (build.rs). `//#include "<path>"` names any of them,
/// so a family keeps its helpers in its own folder (`splat/common/...`).
pub const SHADER_FILES: &[(&str, &str)] = include!(concat!(env!("OUT_DIR"), "/shader_files.rs"));

/// A WGSL source file under `shaders/`.
#[derive(Debug)]
pub struct Shader {
    /// Path relative to `shaders/`, e.g. `ops/matmul.wgsl` (see [`shader!`](crate::shader)).
    pub name: &'static str,
    /// The file's text, `//#include` lines not yet resolved.
    pub source: &'static str,
}

/// The [`Shader`] at a path under `shaders/`, spelled once:
/// `static SHADER: Shader = shader!("ops/conv.wgsl");` embeds the file at
/// build time under that name (which `//#include` lines and error messages use).
#[macro_export]
macro_rules! shader {
    ($path:literal) => {
        $crate::gpu::Shader {
            name: $path,
            source: include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/", $path)),
        }
    };
}

impl Shader {
    /// The source with every `//#include "<path>"` line replaced by that file.
    pub fn resolved_source(&self) -> Result<String> {
        resolve_includes(self.name, self.source)
    }
}

/// Resolves `//#include "<path>"` lines against [`SHADER_FILES`],
/// recursively (a file included twice is inserted once), then expands
/// `//#unroll` blocks (see [`expand_unrolls`]).
pub fn resolve_includes(name: &'static str, source: &str) -> Result<String> {
    let mut out = String::with_capacity(source.len() + 1024);
    let mut seen = Vec::new();
    include_into(name, source, &mut out, &mut seen)?;
    expand_unrolls(name, &out)
}

/// Expands every block between `//#unroll NAME COUNT` and `//#end` into COUNT
/// copies, replacing `{NAME}` by the copy's index 0..COUNT and `{NAME/d}`,
/// `{NAME%d}`, `{NAME*d}`, `{NAME+d}` by that index divided, taken modulo,
/// multiplied or offset by the integer d.
///
/// Kernels for CPU adapters need their register tiles written out: llvmpipe
/// keeps a private array indexed in a loop in memory, 5x slower than
/// named variables (BENCHMARKS.md), and WGSL has no macros.
pub fn expand_unrolls(name: &'static str, source: &str) -> Result<String> {
    let err = |msg: String| GpuError::Shader { name, msg };
    let mut out = String::with_capacity(source.len());
    let mut lines = source.lines();
    while let Some(line) = lines.next() {
        let Some(rest) = line.trim().strip_prefix("//#unroll") else {
            if line.trim() == "//#end" {
                return Err(err("'//#end' without '//#unroll'".into()));
            }
            out.push_str(line);
            out.push('\n');
            continue;
        };
        let mut words = rest.split_whitespace();
        let (Some(var), Some(count), None) = (words.next(), words.next(), words.next()) else {
            return Err(err(format!(
                "expected '//#unroll NAME COUNT', found '{}'",
                line.trim()
            )));
        };
        let count: u32 = count
            .parse()
            .map_err(|_| err(format!("unroll count '{count}' is not an integer")))?;
        let mut body = Vec::new();
        loop {
            match lines.next() {
                Some(l) if l.trim() == "//#end" => break,
                Some(l) if l.trim().starts_with("//#unroll") => {
                    return Err(err("nested '//#unroll' blocks are not supported".into()))
                }
                Some(l) => body.push(l),
                None => return Err(err(format!("'//#unroll {var}' has no '//#end'"))),
            }
        }
        for i in 0..count {
            for l in &body {
                out.push_str(&substitute_index(l, var, i).map_err(err)?);
                out.push('\n');
            }
        }
    }
    Ok(out)
}

/// Replaces `{var}` and `{var<op>d}` in `line` by their values at index `i`.
fn substitute_index(line: &str, var: &str, i: u32) -> std::result::Result<String, String> {
    let mut out = String::with_capacity(line.len());
    let mut rest = line;
    let open = format!("{{{var}");
    while let Some(at) = rest.find(&open) {
        out.push_str(&rest[..at]);
        let tail = &rest[at + open.len()..];
        let close = tail
            .find('}')
            .ok_or_else(|| format!("unclosed '{open}' in '{}'", line.trim()))?;
        let expr = &tail[..close];
        let value = if expr.is_empty() {
            i
        } else {
            let (op, d) = expr.split_at(1);
            let d: u32 = d
                .parse()
                .map_err(|_| format!("bad unroll expression '{open}{expr}}}'"))?;
            match op {
                "/" if d > 0 => i / d,
                "%" if d > 0 => i % d,
                "*" => i * d,
                "+" => i + d,
                _ => return Err(format!("bad unroll expression '{open}{expr}}}'")),
            }
        };
        out.push_str(&value.to_string());
        rest = &tail[close + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

fn include_into(
    name: &'static str,
    source: &str,
    out: &mut String,
    seen: &mut Vec<&'static str>,
) -> Result<()> {
    for line in source.lines() {
        if let Some(rest) = line.trim().strip_prefix("//#include") {
            let path = rest.trim().trim_matches('"');
            let &(file, text) = SHADER_FILES
                .iter()
                .find(|(p, _)| *p == path)
                .ok_or_else(|| GpuError::Shader {
                    name,
                    msg: format!("unknown include '{path}'"),
                })?;
            if !seen.contains(&file) {
                seen.push(file);
                include_into(name, text, out, seen)?;
            }
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    Ok(())
}

/// Parses and validates WGSL with naga, as a test or a build step does.
pub fn validate_wgsl(
    name: &'static str,
    source: &str,
) -> Result<(naga::Module, naga::valid::ModuleInfo)> {
    let module = naga::front::wgsl::parse_str(source).map_err(|e| GpuError::Shader {
        name,
        msg: e.emit_to_string(source),
    })?;
    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::all(),
    )
    .validate(&module)
    .map_err(|e| GpuError::Shader {
        name,
        msg: e.emit_to_string(source),
    })?;
    Ok((module, info))
}

/// The bindings an entry point uses, reflected from its WGSL.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EntryBindings {
    /// Binding index of the uniform parameter block, if the entry uses one.
    pub uniform: Option<u32>,
    /// Size in bytes of the uniform block.
    pub uniform_size: u32,
    /// Storage bindings in binding order, with `true` for read-only.
    pub storage: Vec<(u32, bool)>,
    /// Sampled 2D textures in binding order: binding, view dimension and
    /// sample type (unfilterable float, or unsigned integer).
    pub textures: Vec<(u32, wgpu::TextureViewDimension, wgpu::TextureSampleType)>,
}

/// Reflects the group-0 bindings used by `entry`.
pub fn reflect_entry(
    name: &'static str,
    module: &naga::Module,
    info: &naga::valid::ModuleInfo,
    entry: &str,
) -> Result<EntryBindings> {
    let index = module
        .entry_points
        .iter()
        .position(|e| e.name == entry)
        .ok_or_else(|| GpuError::Shader {
            name,
            msg: format!("no entry point '{entry}'"),
        })?;
    let ep_info = info.get_entry_point(index);
    let mut out = EntryBindings {
        uniform: None,
        uniform_size: 0,
        storage: Vec::new(),
        textures: Vec::new(),
    };
    for (handle, var) in module.global_variables.iter() {
        let Some(binding) = &var.binding else {
            continue;
        };
        if ep_info[handle].is_empty() {
            continue;
        }
        if binding.group != 0 {
            return Err(GpuError::Shader {
                name,
                msg: format!(
                    "'{entry}' uses bind group {}; only group 0 is supported",
                    binding.group
                ),
            });
        }
        match var.space {
            naga::AddressSpace::Uniform => {
                out.uniform = Some(binding.binding);
                out.uniform_size = module.types[var.ty].inner.size(module.to_ctx());
            }
            naga::AddressSpace::Storage { access } => {
                out.storage.push((
                    binding.binding,
                    !access.contains(naga::StorageAccess::STORE),
                ));
            }
            naga::AddressSpace::Handle => match module.types[var.ty].inner {
                naga::TypeInner::Image {
                    dim: naga::ImageDimension::D2,
                    arrayed,
                    class:
                        naga::ImageClass::Sampled {
                            kind: kind @ (naga::ScalarKind::Float | naga::ScalarKind::Uint),
                            multi: false,
                        },
                } => out.textures.push((
                    binding.binding,
                    if arrayed {
                        wgpu::TextureViewDimension::D2Array
                    } else {
                        wgpu::TextureViewDimension::D2
                    },
                    if kind == naga::ScalarKind::Uint {
                        wgpu::TextureSampleType::Uint
                    } else {
                        wgpu::TextureSampleType::Float { filterable: false }
                    },
                )),
                ref other => {
                    return Err(GpuError::Shader {
                        name,
                        msg: format!("binding {} has unsupported type {other:?}", binding.binding),
                    })
                }
            },
            other => {
                return Err(GpuError::Shader {
                    name,
                    msg: format!("binding {} in unsupported space {other:?}", binding.binding),
                })
            }
        }
    }
    out.storage.sort_by_key(|&(b, _)| b);
    out.textures.sort_by_key(|&(b, _, _)| b);
    Ok(out)
}

/// Which pipeline to run: a registered entry point (see [`super::kernel`])
/// and its override constants. Made only from a declared entry, through
/// [`super::kernel::Entry::kernel`].
#[derive(Clone, Debug)]
pub struct KernelSpec {
    info: &'static EntryInfo,
    constants: Vec<(&'static str, f64)>,
}

impl KernelSpec {
    pub(super) fn of(info: &'static EntryInfo) -> Self {
        Self {
            info,
            constants: Vec::new(),
        }
    }

    /// Adds an override constant.
    pub fn with(mut self, name: &'static str, value: impl Into<f64>) -> Self {
        self.constants.push((name, value.into()));
        self
    }

    /// The shader.
    pub fn shader(&self) -> &'static Shader {
        self.info.shader
    }

    /// The entry point name.
    pub fn entry(&self) -> &'static str {
        self.info.entry
    }

    /// The declaration this pipeline comes from.
    pub fn info(&self) -> &'static EntryInfo {
        self.info
    }

    /// `shader::entry`, for messages and profiles.
    pub fn label(&self) -> String {
        format!("{}::{}", self.info.shader.name, self.info.entry)
    }

    fn key(&self) -> PipelineKey {
        let mut constants: Vec<(&'static str, u64)> = self
            .constants
            .iter()
            .map(|&(n, v)| (n, v.to_bits()))
            .collect();
        constants.sort();
        PipelineKey {
            shader: self.info.shader.name,
            entry: self.info.entry,
            constants,
        }
    }
}

/// Cache key: shader file, entry point, override constants (sorted, bitwise).
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct PipelineKey {
    shader: &'static str,
    entry: &'static str,
    constants: Vec<(&'static str, u64)>,
}

/// A compute pipeline with its explicit bind-group layout.
pub(crate) struct CachedPipeline {
    pub pipeline: wgpu::ComputePipeline,
    pub layout: wgpu::BindGroupLayout,
    pub uniform_binding: Option<u32>,
    pub storage_bindings: Vec<u32>,
    pub texture_bindings: Vec<u32>,
}

struct ShaderEntry {
    module: wgpu::ShaderModule,
    naga: naga::Module,
    info: naga::valid::ModuleInfo,
}

/// Pipelines created once per device and reused for every dispatch.
#[derive(Default)]
pub struct PipelineCache {
    shaders: Mutex<HashMap<&'static str, Arc<ShaderEntry>>>,
    pipelines: Mutex<HashMap<PipelineKey, Arc<CachedPipeline>>>,
}

impl PipelineCache {
    /// Number of distinct pipelines created so far.
    pub fn len(&self) -> usize {
        self.pipelines
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .len()
    }

    /// Whether no pipeline was created yet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn shader(&self, device: &wgpu::Device, shader: &'static Shader) -> Result<Arc<ShaderEntry>> {
        let mut shaders = self.shaders.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(s) = shaders.get(shader.name) {
            return Ok(s.clone());
        }
        let source = shader.resolved_source()?;
        let (naga, info) = validate_wgsl(shader.name, &source)?;
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(shader.name),
            source: wgpu::ShaderSource::Wgsl(Cow::Owned(source)),
        });
        let entry = Arc::new(ShaderEntry { module, naga, info });
        shaders.insert(shader.name, entry.clone());
        Ok(entry)
    }

    pub(crate) fn get(
        &self,
        device: &wgpu::Device,
        spec: &KernelSpec,
    ) -> Result<Arc<CachedPipeline>> {
        let key = spec.key();
        if let Some(p) = self
            .pipelines
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(&key)
        {
            return Ok(p.clone());
        }
        let shader = self.shader(device, spec.shader())?;
        let bindings = reflect_entry(spec.shader().name, &shader.naga, &shader.info, spec.entry())?;
        let declared = spec.info().params_size as u32;
        if bindings.uniform_size != declared {
            return Err(GpuError::Shader {
                name: spec.shader().name,
                msg: format!(
                    "'{}': the WGSL uniform block is {} bytes, the declared {} is {declared}",
                    spec.entry(),
                    bindings.uniform_size,
                    spec.info().params
                ),
            });
        }
        let mut entries = Vec::new();
        if let Some(b) = bindings.uniform {
            entries.push(wgpu::BindGroupLayoutEntry {
                binding: b,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            });
        }
        for &(b, read_only) in &bindings.storage {
            entries.push(wgpu::BindGroupLayoutEntry {
                binding: b,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage { read_only },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            });
        }
        for &(b, view_dimension, sample_type) in &bindings.textures {
            entries.push(wgpu::BindGroupLayoutEntry {
                binding: b,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Texture {
                    sample_type,
                    view_dimension,
                    multisampled: false,
                },
                count: None,
            });
        }
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(spec.entry()),
            entries: &entries,
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(spec.entry()),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(spec.entry()),
            layout: Some(&pipeline_layout),
            module: &shader.module,
            entry_point: Some(spec.entry()),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants: &spec.constants,
                zero_initialize_workgroup_memory: false,
            },
            cache: None,
        });
        let cached = Arc::new(CachedPipeline {
            pipeline,
            layout,
            uniform_binding: bindings.uniform,
            storage_bindings: bindings.storage.iter().map(|&(b, _)| b).collect(),
            texture_bindings: bindings.textures.iter().map(|&(b, _, _)| b).collect(),
        });
        self.pipelines
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(key, cached.clone());
        Ok(cached)
    }
}
