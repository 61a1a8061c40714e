//! The whole runs besides a single reconstruction: manifests and shards (`batch`), a growing
//! keypoint folder (`live`), throughput (`bench`) and the CPU/GPU contract (`verify`).

pub mod batch;
pub mod bench;
pub mod live;
pub mod verify;
