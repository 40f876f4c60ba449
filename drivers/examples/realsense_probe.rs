//! Opens the first RealSense camera and reads one frame, or plays a RealSense recording back as
//! fast as it goes and prints frames per second through the device path (feature `realsense`):
//!
//!     cargo run --release -p drivers --features realsense --example realsense_probe
//!     cargo run --release -p drivers --features realsense --example realsense_probe -- --bag F.bag [--centres]

use std::time::{Duration, Instant};

use drivers::realsense::bag::BagPlayback;
use drivers::realsense::convert::AlignMethod;
use drivers::realsense::device::{RealSenseCamera, RealSenseSettings, RealSenseSource};
use drivers::Camera;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--bag") {
        let Some(path) = args.get(i + 1) else {
            eprintln!("--bag needs a file");
            std::process::exit(2);
        };
        bench(std::path::Path::new(path));
        return;
    }
    let settings = RealSenseSettings {
        source: RealSenseSource::Device { serial: None },
        width: 1280,
        height: 720,
        fps: 30,
        frame_id: "camera_color_optical_frame".into(),
        timeout: 3.0,
        align: AlignMethod::Librealsense,
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()
        .expect("runtime");
    match RealSenseCamera::open(&settings) {
        Ok(cam) => match rt.block_on(cam.next_frame()) {
            Ok(f) => println!(
                "frame {}x{} depth {}, colour {}",
                f.depth.width,
                f.depth.height,
                f.depth.encoding,
                f.color.is_some()
            ),
            Err(e) => println!("camera opened, no frame: {e}"),
        },
        Err(e) => println!("no camera: {e}"),
    }
}

/// Every frame of a recording through playback, align and conversion, as fast as it goes.
fn bench(path: &std::path::Path) {
    let align = if std::env::args().any(|a| a == "--centres") {
        AlignMethod::Centres
    } else {
        AlignMethod::Librealsense
    };
    let mut p = match BagPlayback::open(path, false, align, "camera_color_optical_frame") {
        Ok(p) => p,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    println!("{}: streams {:?}", path.display(), p.streams());
    let started = Instant::now();
    let mut n = 0usize;
    let mut size = (0, 0);
    loop {
        match p.next_frame(Duration::from_secs(10)) {
            Ok(Some(f)) => {
                n += 1;
                size = (f.depth.width, f.depth.height);
            }
            Ok(None) => break,
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(1);
            }
        }
    }
    let total = started.elapsed().as_secs_f64();
    let s = p.stats();
    let per = |x: f64| x / n.max(1) as f64 * 1e3;
    println!("| frames | size | frames/s | read+decode ms | align ms | convert ms | total ms |");
    println!("|---|---|---|---|---|---|---|");
    println!(
        "| {n} ({} framesets, {} unpaired) | {}x{} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
        s.framesets,
        s.unpaired,
        size.0,
        size.1,
        n as f64 / total,
        per(s.read_seconds),
        per(s.align_seconds),
        per(s.convert_seconds),
        per(total)
    );
}
