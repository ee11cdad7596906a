//! The GPU layer's error paths and bookkeeping: no adapter, oversized tensors,
//! broken shaders, wrong bindings, arenas split at the binding limit, timestamps.

mod common;
use common::*;
use geoaware::gpu::{AdapterRequest, Arena, Gpu, GpuError, Grid, KernelSpec, Plan};
use geoaware::ops::elementwise::{self as ew, EwParams};
use geoaware::shaders::{Shader, ELEMENTWISE};

#[test]
fn unknown_adapter_name_is_a_clear_error_naming_the_fix() {
    let req = AdapterRequest { adapter: Some("no-such-adapter-xyz".into()), ..Default::default() };
    let e = Gpu::new(&req).err().expect("no adapter can match").to_string();
    assert!(e.contains("no GPU adapter") && e.contains("apt-get install"), "{e}");
    // Where adapters exist, the error names the request and lists them.
    if gpu().is_some() {
        assert!(e.contains("no-such-adapter-xyz") && e.contains("adapters present"), "{e}");
    }
}

#[test]
fn oversized_tensor_is_an_error_naming_it() {
    let Some(gpu) = gpu() else { return };
    let too_many = gpu.limits.max_storage_buffer_binding_size as usize / 4 + 1;
    let e = gpu.tensor("huge_activation", &[too_many]).unwrap_err();
    assert!(matches!(e, GpuError::TooLarge { .. }), "{e}");
    let msg = e.to_string();
    assert!(msg.contains("huge_activation") && msg.contains("max_storage_buffer_binding_size"), "{msg}");
}

static BROKEN: Shader = Shader { name: "broken_test.wgsl", source: "fn oops( { }" };

#[test]
fn broken_shader_is_reported_with_its_name() {
    let Some(gpu) = gpu() else { return };
    let e = gpu.pipeline(&BROKEN, "main", &[]).unwrap_err().to_string();
    assert!(e.contains("broken_test.wgsl"), "{e}");
}

#[test]
fn missing_entry_point_is_reported_with_shader_and_entry() {
    let Some(gpu) = gpu() else { return };
    let e = gpu.pipeline(&ELEMENTWISE, "no_such_entry", &[("WG", 64.0)]).unwrap_err().to_string();
    assert!(e.contains("elementwise.wgsl") && e.contains("no_such_entry"), "{e}");
}

#[test]
fn wrong_binding_count_is_reported_with_the_kernel_label() {
    let Some(gpu) = gpu() else { return };
    let x = gpu.tensor("x", &[8]).unwrap();
    let e = gpu
        .kernel(KernelSpec {
            label: "relu_missing_output".into(),
            shader: &ELEMENTWISE,
            entry: "relu_forward",
            constants: vec![("WG", 64.0)],
            params: EwParams { n: 8, _pad: [0; 3] },
            tensors: vec![&x],
            grid: Grid::Threads { n: 8, wg: 64 },
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("relu_missing_output"), "{e}");
}

#[test]
fn arena_splits_into_chunks_at_the_binding_limit() {
    let Some(gpu) = gpu() else { return };
    let cap = gpu.limits.max_storage_buffer_binding_size as usize / 4;
    let big = cap * 6 / 10;
    let entries = vec![("a".to_string(), vec![big]), ("b".to_string(), vec![big]), ("c".to_string(), vec![3])];
    let arena = Arena::new(gpu, "p", &entries).unwrap();
    assert_eq!(arena.chunks.len(), 2);
    assert_eq!(arena.entries[1].offset, 0, "b starts a new chunk");
    let align = gpu.limits.min_storage_buffer_offset_alignment as u64;
    assert_eq!(arena.entries[2].offset % align, 0);
    // Entries are usable tensors: write c, read it back.
    gpu.write(&arena.entries[2], &[1.0, 2.0, 3.0]).unwrap();
    assert_eq!(gpu.read(&arena.entries[2]).unwrap(), vec![1.0, 2.0, 3.0]);
    let too_big = vec![("w".to_string(), vec![cap + 1])];
    let e = Arena::new(gpu, "p", &too_big).unwrap_err().to_string();
    assert!(e.contains("p.w"), "{e}");
}

#[test]
fn plan_orders_dispatches_and_timestamps_are_positive() {
    let Some(gpu) = gpu() else { return };
    let n = 1000;
    let x = gpu.tensor_from("x", &[n], &to32(&rand_vec(5, n))).unwrap();
    let y = gpu.tensor("y", &[n]).unwrap();
    let z = gpu.tensor("z", &[n]).unwrap();
    let mut plan = Plan::new();
    plan.add(ew::relu_forward(gpu, &x, &y).unwrap());
    plan.add(ew::relu_backward(gpu, &y, &y, &z).unwrap());
    gpu.run(&plan).unwrap();
    let want = ew::cpu::relu_forward(&to64(&gpu.read(&x).unwrap()));
    assert_close("z = relu(x) read after y was written", &gpu.read(&z).unwrap(), &want, 0.0, 0.0);
    if gpu.info.timestamps {
        let t = gpu.time_plan(&plan, 3).unwrap().expect("timestamps");
        assert_eq!(t.len(), 2);
        assert!(t.iter().all(|&ns| ns > 0.0), "{t:?}");
    }
}

#[test]
fn compile_plan_dispatches_one_workgroup_of_each_kernel_last_first() {
    let Some(gpu) = gpu() else { return };
    let n = 1 << 16;
    let (ones, twos, dst) =
        (gpu.tensor("ones", &[n]).unwrap(), gpu.tensor("twos", &[n]).unwrap(), gpu.tensor("dst", &[n]).unwrap());
    gpu.write(&ones, &vec![1.0; n]).unwrap();
    gpu.write(&twos, &vec![2.0; n]).unwrap();
    gpu.write(&dst, &vec![0.0; n]).unwrap();
    let mut plan = Plan::new();
    plan.push(ew::copy(gpu, &ones, &dst).unwrap());
    plan.push(ew::copy(gpu, &twos, &dst).unwrap());
    gpu.compile_plan(&plan).unwrap();
    let got = gpu.read(&dst).unwrap();
    // The plan's last kernel went first, so the first kernel's 1.0 is what stands,
    // over one workgroup's elements only.
    let written = got.iter().take_while(|&&v| v == 1.0).count();
    assert!(written > 0 && written < n / 4, "{written} of {n} elements written");
    assert!(got[written..].iter().all(|&v| v == 0.0), "only the first workgroup's elements are written");
    // The plan itself is unchanged: run in order, the second copy wins everywhere.
    gpu.run(&plan).unwrap();
    assert!(gpu.read(&dst).unwrap().iter().all(|&v| v == 2.0));
}

#[test]
fn a_twin_device_opens_the_same_adapter_and_family() {
    for (family, gpu) in gpus() {
        let twin = Gpu::new(&gpu.twin).unwrap();
        assert_eq!(twin.info.name, gpu.info.name, "{family}");
        assert_eq!(twin.caps.subgroup_kernels(), gpu.caps.subgroup_kernels(), "{family}");
    }
}

/// The demo config's training step on `gpu`: the losses of 3 steps on fixed
/// random batches (a random perceptual network: no weight file needed).
fn demo_step_losses(gpu: &Gpu) -> Vec<[f32; 3]> {
    use geoaware::model::forward::HostBatch;
    let cfg: geoaware::run::TrainConfig =
        geoaware::config::load_text(geoaware::run::config::DEMO_NVS_CONFIG, "configs/demo.toml", &[]).unwrap();
    let net = geoaware::train::PerceptualNet::random(gpu, &cfg.loss).unwrap();
    let mut st = cfg.plan_step(gpu, Some(net)).unwrap();
    let (b, s) = (cfg.batch.size, cfg.model.size);
    let mut out = Vec::new();
    for k in 0..3u64 {
        let v = |seed: u64| rand_vec(seed, b * 3 * s * s).into_iter().map(|x| x as f32).collect::<Vec<f32>>();
        let hb = HostBatch {
            images: v(10 * k + 1),
            targets: v(10 * k + 2),
            backgrounds: v(10 * k + 3),
            rotations: (0..b).flat_map(|_| [0.0f32, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]).collect(),
            perm: (0..b as u32).map(|i| i ^ 1).collect(),
        };
        st.upload(gpu, &hb).unwrap();
        st.run(gpu).unwrap();
        let l = st.read_losses(gpu).unwrap();
        out.push([l.total, l.pixel, l.perceptual]);
    }
    out
}

#[test]
fn a_device_with_webgpus_default_limits_trains_the_demo_step_as_the_adapter_does() {
    use geoaware::gpu::LimitsChoice;
    let Some(gpu) = gpu() else { return };
    let req = AdapterRequest { limits: LimitsChoice::WebGpu, ..gpu.twin.clone() };
    let web = Gpu::new(&req).unwrap();
    let d = wgpu::Limits::default();
    assert_eq!(web.limits.max_storage_buffer_binding_size, d.max_storage_buffer_binding_size);
    assert_eq!(web.limits.max_compute_workgroups_per_dimension, d.max_compute_workgroups_per_dimension);
    assert_eq!(web.limits.max_storage_buffers_per_shader_stage, d.max_storage_buffers_per_shader_stage);
    assert!(web.info.to_string().contains("WebGPU's defaults"), "{}", web.info);
    let (a, w) = (demo_step_losses(gpu), demo_step_losses(&web));
    assert!(a.iter().flatten().all(|v| v.is_finite()), "{a:?}");
    assert_eq!(a, w, "the same losses under WebGPU's limits");
}

#[test]
fn a_plan_names_the_entry_points_it_runs_once_each_in_order() {
    let Some(gpu) = gpu() else { return };
    let x = gpu.tensor_from("x", &[8], &[1.0; 8]).unwrap();
    let y = gpu.tensor("y", &[8]).unwrap();
    let mut plan = Plan::new();
    plan.add(ew::relu_forward(gpu, &x, &y).unwrap());
    plan.add(ew::relu_forward(gpu, &y, &x).unwrap());
    let dx = gpu.tensor("dx", &[8]).unwrap();
    plan.add(ew::relu_backward(gpu, &y, &x, &dx).unwrap());
    let names = plan.entry_points();
    assert_eq!(names.len(), 2, "{names:?}");
    assert!(names[0].starts_with("relu_forward") && names[1].starts_with("relu_backward"), "{names:?}");
}
