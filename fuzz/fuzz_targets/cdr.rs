//! Every ROS 2 message type Hydra decodes, on arbitrary bytes: decoding returns a value or an
//! error, never panics; a value re-encodes and decodes to itself.
#![no_main]

use drivers::action::*;
use drivers::msg::*;
use libfuzzer_sys::fuzz_target;

fn check<T: RosMessage>(data: &[u8]) {
    if let Ok(v) = T::decode(data) {
        // Bytes, not values: NaN fields are not equal to themselves.
        let bytes = v.encode();
        let again = T::decode(&bytes).expect("a re-encoded message decodes");
        assert_eq!(again.encode(), bytes);
    }
}

fuzz_target!(|data: &[u8]| {
    check::<JointState>(data);
    check::<Image>(data);
    check::<CompressedImage>(data);
    check::<CameraInfo>(data);
    check::<TransformStamped>(data);
    check::<TfMessage>(data);
    check::<JointTrajectory>(data);
    check::<FjtGoal>(data);
    check::<FjtResult>(data);
    check::<FjtFeedback>(data);
    check::<SendGoalRequest>(data);
    check::<SendGoalResponse>(data);
    check::<GetResultRequest>(data);
    check::<GetResultResponse>(data);
    check::<CancelGoalRequest>(data);
    check::<CancelGoalResponse>(data);
    check::<FeedbackMessage>(data);
    check::<GoalStatusArray>(data);
});
