//! Criterion benches of the engine on setting S1 (see `certipose::bench`): the corrector and
//! both certificates, GPU (device built once) and CPU. `CERTIPOSE_BENCH_QUICK=1` shrinks the
//! batches for CI. Benches report; they assert nothing.

use std::path::Path;

use certipose::backend::{Backend, CpuBackend, GpuBackend};
use certipose::bench::{bench_library, s1_batches, s1_params};
use certipose::certificate::CertificateParams;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn engine(c: &mut Criterion) {
    let quick = std::env::var_os("CERTIPOSE_BENCH_QUICK").is_some();
    let batch = if quick { 8 } else { 256 };
    let library = bench_library(Path::new("assets/models")).expect("bundled models");
    let (corr, cert) = s1_batches(&library, batch, 0).expect("S1 instances");
    let params = [s1_params()];
    let cert_params = [CertificateParams::default()];
    let mut backends: Vec<(&str, Box<dyn Backend>)> = vec![("cpu", Box::new(CpuBackend))];
    match GpuBackend::new() {
        Ok(g) => backends.insert(0, ("gpu", Box::new(g))),
        Err(e) => eprintln!("skipping GPU benches: {e}"),
    }
    let mut group = c.benchmark_group("s1");
    group.sample_size(10);
    group.throughput(Throughput::Elements(batch as u64));
    for (name, backend) in &backends {
        group.bench_function(format!("corrector/{name}/{batch}"), |b| {
            b.iter(|| backend.correct(&library, &params, &corr).expect("correct"))
        });
        group.bench_function(format!("certificates/{name}/{batch}"), |b| {
            b.iter(|| {
                backend
                    .certify(&library, &cert_params, &cert)
                    .expect("certify")
            })
        });
    }
    group.finish();
}

criterion_group!(benches, engine);
criterion_main!(benches);
