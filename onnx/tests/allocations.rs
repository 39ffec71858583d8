//! tract's own allocations per call are counted and constant across 10,000 calls; filling the
//! inputs and reading the outputs allocates nothing.

use dribble_onnx::author::{Activation, BatchAxis, LinearStyle, OnnxGraph, WeightStorage};
use dribble_onnx::{CountingAllocator, Model, TensorSpec, counting_active, thread_allocations};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn tract_allocations_per_call_are_constant_over_10000_calls() {
    assert!(counting_active());
    let dir = dribble_test_support::scratch("onnx-alloc");
    let path = dir.join("actor.onnx");
    let mut g = OnnxGraph::new("actor", 9, BatchAxis::Dynamic);
    let x = g.input("obs", 53);
    let h = g.mlp(&x, &[512, 256, 128], Activation::Elu, LinearStyle::Gemm);
    let y = g.linear(&h, 12, LinearStyle::Gemm, 1.0);
    g.output("actions", &y);
    g.write(&path, WeightStorage::Embedded).unwrap();
    let mut model = Model::load(
        &path,
        &[TensorSpec::vector("obs", 53)],
        &[TensorSpec::vector("actions", 12)],
    )
    .unwrap();
    // Warm-up: the first two calls size tract's scratch space (53 allocations here, then 29).
    model.run().unwrap();
    model.run().unwrap();
    let mut per_call = Vec::with_capacity(10_000);
    let mut outside_tract = 0;
    for step in 0..10_000u32 {
        let before = thread_allocations();
        let input = model.input_mut(0);
        input[(step % 53) as usize] = step as f32 * 1e-4;
        let filled = thread_allocations();
        model.run().unwrap();
        let ran = thread_allocations();
        let sum: f32 = model.output(0).iter().sum();
        std::hint::black_box(sum);
        outside_tract += (filled - before) + (thread_allocations() - ran);
        per_call.push(model.stats().last_allocations);
    }
    assert_eq!(outside_tract, 0, "input/output buffer access allocated");
    let first = per_call[0];

    assert!(
        per_call.iter().all(|&n| n == first),
        "allocations per call vary: min {} max {}",
        per_call.iter().min().unwrap(),
        per_call.iter().max().unwrap()
    );
    let stats = model.stats();
    assert_eq!(stats.runs, 10_002);
    assert_eq!(stats.min_allocations, first);
    // Bounded: tract 0.23 was measured at about 30 per run for a reused SimpleState.
    assert!(first <= 64, "{first} allocations per call");
    println!(
        "tract allocations per call: {first} (constant over 10,000 calls); mean latency {} ns",
        stats.total_ns / stats.runs
    );
}
