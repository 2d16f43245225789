//! Permute, narrow and concat against their CPU references.

use splatting_tapir::ops::{narrow, Concat, HostTensor, Permute};

use crate::common::{ctx, random};

#[test]
fn permute_matches_reference() {
    let c = ctx();
    let x = random(&[2, 3, 5, 7], 1);
    let gx = x.to_gpu(c).unwrap();
    for perm in [
        vec![0, 2, 1, 3],
        vec![3, 2, 1, 0],
        vec![1, 0, 3, 2],
        vec![0, 1, 2, 3],
    ] {
        let op = Permute { perm };
        let got = HostTensor::from_gpu(c, &op.forward(c, &gx).unwrap()).unwrap();
        assert_eq!(got, op.reference(&x), "{op:?}");
    }
    assert!(Permute {
        perm: vec![0, 0, 1, 2]
    }
    .forward(c, &gx)
    .is_err());
}

#[test]
fn narrow_and_concat_round_trip() {
    let c = ctx();
    let x = random(&[3, 10, 4], 2);
    let gx = x.to_gpu(c).unwrap();
    let parts: Vec<_> = [(0, 3), (3, 6), (9, 1)]
        .iter()
        .map(|&(s, l)| narrow(c, &gx, 1, s, l).unwrap())
        .collect();
    let host: Vec<HostTensor> = parts
        .iter()
        .map(|t| HostTensor::from_gpu(c, t).unwrap())
        .collect();
    assert_eq!(host[1].shape, vec![3, 6, 4]);
    assert_eq!(host[1].data[0], x.data[3 * 4]);
    let cat = Concat { axis: 1 };
    let back = cat.forward(c, &parts.iter().collect::<Vec<_>>()).unwrap();
    assert_eq!(HostTensor::from_gpu(c, &back).unwrap(), x);
    assert_eq!(cat.reference(&host.iter().collect::<Vec<_>>()), x);
    assert!(narrow(c, &gx, 1, 8, 3).is_err());
}
