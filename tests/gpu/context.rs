//! Context creation, embedding, pooling, caching and the binding limit.

use splatting_tapir::gpu::{ContextOptions, GpuContext, GpuError, Tensor};
use splatting_tapir::ops::matmul::MatmulKernel;
use splatting_tapir::ops::{Activation, HostTensor, Matmul, Unary};

use crate::common::{assert_close, ctx, random, TOL};

#[test]
fn describes_adapter_and_real_limits() {
    let c = ctx();
    let d = c.describe();
    assert!(d.contains("adapter:"), "{d}");
    // The device carries the adapter's own limits, not wgpu's defaults: the
    // same adapter, found again, reports exactly the context's limits.
    let instance =
        wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapter = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()))
        .into_iter()
        .find(|a| a.get_info() == *c.adapter_info())
        .expect("the context's adapter is enumerable");
    assert_eq!(
        *c.limits(),
        adapter.limits(),
        "device limits vs the adapter's"
    );
    // A control: a device made with wgpu's defaults, embedded, reports those,
    // so the comparison above would catch a context that asked for defaults.
    let (device, queue) =
        pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor::default()))
            .expect("a default device");
    let embedded = GpuContext::from_device(device, queue);
    assert_eq!(
        embedded.limits().max_storage_buffer_binding_size,
        wgpu::Limits::default().max_storage_buffer_binding_size
    );
    if adapter.limits() != wgpu::Limits::default() {
        assert_ne!(*embedded.limits(), *c.limits());
    }
    assert!(c.max_binding_bytes() >= 128 << 20);
}

#[test]
fn unknown_adapter_name_is_a_clear_error() {
    let options = ContextOptions {
        adapter_name: Some("no-such-adapter-7f3a".into()),
        ..ContextOptions::default()
    };
    match GpuContext::new(&options) {
        Err(e @ GpuError::NoAdapter { .. }) => {
            let msg = e.to_string();
            assert!(msg.contains("mesa-vulkan-drivers"), "{msg}");
            assert!(msg.contains("no-such-adapter-7f3a"), "{msg}");
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("an adapter matched a nonsense name"),
    }
}

#[test]
fn embeds_in_an_existing_device() {
    // The application owns the instance, adapter and device.
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    desc.backends = wgpu::Backends::PRIMARY;
    let instance = wgpu::Instance::new(desc);
    let adapter =
        pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
            .expect("an adapter (install mesa-vulkan-drivers for lavapipe)");
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("host app"),
        required_limits: adapter.limits(),
        ..Default::default()
    }))
    .expect("device");
    let ext = GpuContext::from_device(device.clone(), queue.clone());
    assert_eq!(ext.adapter_info().name, adapter.get_info().name);
    let a = random(&[5, 7], 1);
    let b = random(&[7, 3], 2);
    let mm = Matmul::default();
    let got = HostTensor::from_gpu(
        &ext,
        &mm.forward(
            &ext,
            &a.to_gpu(&ext).unwrap(),
            &b.to_gpu(&ext).unwrap(),
            None,
        )
        .unwrap(),
    )
    .unwrap();
    assert_close(
        &got,
        &mm.reference(&a, &b, None),
        TOL,
        "matmul on an embedded device",
    );
    // A buffer the application created is usable as a tensor.
    let buf = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("app buffer"),
        size: 16,
        usage: wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    queue.write_buffer(&buf, 0, bytemuck::cast_slice(&[1.0f32, -2.0, 3.0, -4.0]));
    let t = Tensor::from_buffer(buf, &[4]).unwrap();
    let r = Unary::act(Activation::Relu).forward(&ext, &t).unwrap();
    assert_eq!(r.to_vec(&ext).unwrap(), vec![1.0, 0.0, 3.0, 0.0]);
}

#[test]
fn pool_reuses_buffers_between_calls() {
    // A private context, so other tests' allocations don't interleave.
    let c = GpuContext::new(&ContextOptions::default()).unwrap();
    let x = Tensor::from_slice(&c, &[1.0; 1000], &[1000]).unwrap();
    let run = |c: &GpuContext| {
        let y = Unary::scale(2.0).forward(c, &x).unwrap();
        let z = Unary::scale(3.0).forward(c, &y).unwrap();
        z.to_vec(c).unwrap()
    };
    assert_eq!(run(&c)[0], 6.0);
    let first = c.pool().stats();
    assert_eq!(run(&c)[999], 6.0);
    let second = c.pool().stats();
    assert_eq!(
        second.created, first.created,
        "second run allocated new buffers"
    );
    assert!(second.reused >= first.reused + 2);
    let pipelines = c.pipelines().len();
    run(&c);
    assert_eq!(c.pipelines().len(), pipelines, "pipelines are cached");
}

#[test]
fn tensor_over_binding_limit_is_rejected_with_the_limit() {
    let c = ctx();
    let limit = c.max_binding_bytes();
    let n = (limit / 4 + 1) as usize;
    if (n as u64 * 4) > c.limits().max_buffer_size {
        // Then creation itself must fail clearly.
        let e = Tensor::zeros(c, &[n]).unwrap_err();
        assert!(matches!(e, GpuError::BufferTooLarge { .. }), "{e}");
        return;
    }
    let big = Tensor::uninit(c, &[n]).expect("a buffer just over the binding limit");
    let e = Unary::scale(1.0).forward(c, &big).unwrap_err();
    match &e {
        GpuError::BindingTooLarge {
            limit: l, bytes, ..
        } => {
            assert_eq!(*l, limit);
            assert_eq!(*bytes, n as u64 * 4);
        }
        other => panic!("wrong error: {other}"),
    }
    assert!(
        e.to_string().contains("max_storage_buffer_binding_size"),
        "{e}"
    );
}

#[test]
fn readback_round_trips_and_reshape_shares_storage() {
    let c = ctx();
    let data: Vec<f32> = (0..24).map(|i| i as f32 * 0.5 - 3.0).collect();
    let t = Tensor::from_slice(c, &data, &[2, 3, 4]).unwrap();
    let r = t.reshape(&[6, 4]).unwrap();
    assert!(r.shares_storage(&t));
    assert_eq!(r.to_vec(c).unwrap(), data);
    assert!(t.reshape(&[5, 5]).is_err());
    assert!(Tensor::from_slice(c, &data, &[5]).is_err());
}

/// Kernel profiling counts each dispatch once under its kernel's name, keeps
/// results unchanged, and stops (and forgets) when turned off.
#[test]
fn kernel_profiling_times_every_dispatch() {
    let c = GpuContext::new(&ContextOptions::default()).unwrap();
    let (a, b) = (random(&[33, 20], 1), random(&[20, 17], 2));
    let (ta, tb) = (a.to_gpu(&c).unwrap(), b.to_gpu(&c).unwrap());
    let mm = Matmul::default();
    let plain = mm.forward(&c, &ta, &tb, None).unwrap().to_vec(&c).unwrap();
    c.set_kernel_profiling(true);
    let relu = Unary::act(Activation::Relu);
    let y = mm.forward(&c, &ta, &tb, None).unwrap();
    let z = relu.forward(&c, &y).unwrap();
    relu.forward(&c, &z).unwrap();
    assert_eq!(y.to_vec(&c).unwrap(), plain);
    let profile = c.kernel_profile();
    // Exactly one matmul dispatch, of the kernel `kernel_for` says runs,
    // and two element-wise ones: nothing else.
    let total: u64 = profile.iter().map(|k| k.calls).sum();
    assert_eq!(total, 3, "{profile:?}");
    let entry = match mm.kernel_for(&c, &[33, 20], &[20, 17]).unwrap() {
        MatmulKernel::Register { .. } => "::matmul_reg",
        MatmulKernel::Tiled { .. } => "::matmul_tiled",
        other => panic!("K = 20, N = 17 cannot run {other:?}"),
    };
    let matmul = profile
        .iter()
        .find(|k| k.kernel.starts_with("ops/matmul"))
        .unwrap_or_else(|| panic!("no matmul in {profile:?}"));
    assert!(
        matmul.kernel.ends_with(entry),
        "{} ran, not {entry}",
        matmul.kernel
    );
    assert!(matmul.calls == 1 && matmul.secs > 0.0, "{matmul:?}");
    let unary: u64 = profile
        .iter()
        .filter(|k| k.kernel.starts_with("ops/elementwise"))
        .map(|k| k.calls)
        .sum();
    assert_eq!(unary, 2, "{profile:?}");
    assert!(profile.windows(2).all(|w| w[0].secs >= w[1].secs));
    let table = splatting_tapir::gpu::KernelTime::table(&profile);
    assert!(
        table.contains(&matmul.kernel) && table.contains("| total |"),
        "{table}"
    );
    c.set_kernel_profiling(false);
    mm.forward(&c, &ta, &tb, None).unwrap();
    c.sync().unwrap();
    assert!(c.kernel_profile().is_empty());
}

/// A tensor larger than one binding may be is still filled, piece by piece
/// (the trainer's Adam moments for a million SH-3 splats are 192 MB).
#[test]
fn a_tensor_over_the_binding_limit_is_filled_to_its_last_element() {
    let c = ctx();
    let n = (c.max_binding_bytes() / 4) as usize + 1000;
    if (n as u64 * 4) > c.limits().max_buffer_size {
        panic!("the adapter's buffers cannot exceed its binding limit: nothing to test");
    }
    let t = Tensor::full(c, &[n], 2.5).unwrap();
    let v = t.to_vec(c).unwrap();
    assert_eq!(v.len(), n);
    let wrong = v.iter().filter(|&&x| x != 2.5).count();
    assert_eq!(wrong, 0, "{wrong} of {n} elements not filled");
}
