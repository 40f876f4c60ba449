//! control_msgs/action/FollowJointTrajectory and the ROS 2 action wrappers around it
//! (action_msgs: SendGoal, GetResult, CancelGoal services; FeedbackMessage and
//! GoalStatusArray topics), in the layout of control_msgs >= 4 (Jazzy and later: component
//! tolerances and the multi-DOF trajectory are part of the goal).

use crate::cdr::{CdrReader, CdrWriter};
use crate::msg::{Duration, Header, JointTrajectory, JointTrajectoryPoint, RosMessage, Time};
use crate::Error;

pub type GoalId = [u8; 16];

/// action_msgs/GoalStatus values.
pub mod status {
    pub const UNKNOWN: i8 = 0;
    pub const ACCEPTED: i8 = 1;
    pub const EXECUTING: i8 = 2;
    pub const CANCELING: i8 = 3;
    pub const SUCCEEDED: i8 = 4;
    pub const CANCELED: i8 = 5;
    pub const ABORTED: i8 = 6;
}

/// FollowJointTrajectory result error codes.
pub mod error_code {
    pub const SUCCESSFUL: i32 = 0;
    pub const INVALID_GOAL: i32 = -1;
    pub const INVALID_JOINTS: i32 = -2;
    pub const OLD_HEADER_TIMESTAMP: i32 = -3;
    pub const PATH_TOLERANCE_VIOLATED: i32 = -4;
    pub const GOAL_TOLERANCE_VIOLATED: i32 = -5;
}

/// control_msgs/JointTolerance.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointTolerance {
    pub name: String,
    pub position: f64,
    pub velocity: f64,
    pub acceleration: f64,
}

impl JointTolerance {
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            name: r.string("tolerance.name")?,
            position: r.f64("tolerance.position")?,
            velocity: r.f64("tolerance.velocity")?,
            acceleration: r.f64("tolerance.acceleration")?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        w.string(&self.name);
        w.f64(self.position);
        w.f64(self.velocity);
        w.f64(self.acceleration);
    }
}

/// control_msgs/JointComponentTolerance (multi-DOF joints).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointComponentTolerance {
    pub joint_name: String,
    pub component: u16,
    pub position: f64,
    pub velocity: f64,
    pub acceleration: f64,
}

impl JointComponentTolerance {
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            joint_name: r.string("component_tolerance.joint_name")?,
            component: r.u16("component_tolerance.component")?,
            position: r.f64("component_tolerance.position")?,
            velocity: r.f64("component_tolerance.velocity")?,
            acceleration: r.f64("component_tolerance.acceleration")?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        w.string(&self.joint_name);
        w.u16(self.component);
        w.f64(self.position);
        w.f64(self.velocity);
        w.f64(self.acceleration);
    }
}

/// trajectory_msgs/MultiDOFJointTrajectoryPoint: transforms as (x, y, z, qx, qy, qz, qw),
/// twists as (linear, angular).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MultiDofPoint {
    pub transforms: Vec<[f64; 7]>,
    pub velocities: Vec<[f64; 6]>,
    pub accelerations: Vec<[f64; 6]>,
    pub time_from_start: Duration,
}

impl MultiDofPoint {
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            transforms: r.seq("multi_dof.transforms", 56, |r| {
                r.f64_array("multi_dof.transform")
            })?,
            velocities: r.seq("multi_dof.velocities", 48, |r| {
                r.f64_array("multi_dof.velocity")
            })?,
            accelerations: r.seq("multi_dof.accelerations", 48, |r| {
                r.f64_array("multi_dof.acceleration")
            })?,
            time_from_start: Duration::read(r, "multi_dof.time_from_start")?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        w.u32(self.transforms.len() as u32);
        self.transforms.iter().for_each(|t| w.f64_array(t));
        w.u32(self.velocities.len() as u32);
        self.velocities.iter().for_each(|t| w.f64_array(t));
        w.u32(self.accelerations.len() as u32);
        self.accelerations.iter().for_each(|t| w.f64_array(t));
        self.time_from_start.write(w);
    }
}

/// trajectory_msgs/MultiDOFJointTrajectory.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MultiDofTrajectory {
    pub header: Header,
    pub joint_names: Vec<String>,
    pub points: Vec<MultiDofPoint>,
}

impl MultiDofTrajectory {
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            header: Header::read(r)?,
            joint_names: r.strings("multi_dof_trajectory.joint_names")?,
            points: r.seq("multi_dof_trajectory.points", 20, MultiDofPoint::read)?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.strings(&self.joint_names);
        w.u32(self.points.len() as u32);
        self.points.iter().for_each(|p| p.write(w));
    }
}

/// FollowJointTrajectory goal.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FjtGoal {
    pub trajectory: JointTrajectory,
    pub multi_dof_trajectory: MultiDofTrajectory,
    pub path_tolerance: Vec<JointTolerance>,
    pub component_path_tolerance: Vec<JointComponentTolerance>,
    pub goal_tolerance: Vec<JointTolerance>,
    pub component_goal_tolerance: Vec<JointComponentTolerance>,
    pub goal_time_tolerance: Duration,
}

impl RosMessage for FjtGoal {
    const TYPE_NAME: &'static str = "control_msgs/action/FollowJointTrajectory_Goal";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            trajectory: JointTrajectory::read(r)?,
            multi_dof_trajectory: MultiDofTrajectory::read(r)?,
            path_tolerance: r.seq("path_tolerance", 32, JointTolerance::read)?,
            component_path_tolerance: r.seq(
                "component_path_tolerance",
                32,
                JointComponentTolerance::read,
            )?,
            goal_tolerance: r.seq("goal_tolerance", 32, JointTolerance::read)?,
            component_goal_tolerance: r.seq(
                "component_goal_tolerance",
                32,
                JointComponentTolerance::read,
            )?,
            goal_time_tolerance: Duration::read(r, "goal_time_tolerance")?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        self.trajectory.write(w);
        self.multi_dof_trajectory.write(w);
        write_seq(w, &self.path_tolerance, JointTolerance::write);
        write_seq(
            w,
            &self.component_path_tolerance,
            JointComponentTolerance::write,
        );
        write_seq(w, &self.goal_tolerance, JointTolerance::write);
        write_seq(
            w,
            &self.component_goal_tolerance,
            JointComponentTolerance::write,
        );
        self.goal_time_tolerance.write(w);
    }
}

fn write_seq<T>(w: &mut CdrWriter, v: &[T], f: impl Fn(&T, &mut CdrWriter)) {
    w.u32(v.len() as u32);
    v.iter().for_each(|x| f(x, w));
}

/// FollowJointTrajectory result.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FjtResult {
    pub error_code: i32,
    pub error_string: String,
}

impl RosMessage for FjtResult {
    const TYPE_NAME: &'static str = "control_msgs/action/FollowJointTrajectory_Result";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            error_code: r.i32("error_code")?,
            error_string: r.string("error_string")?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        w.i32(self.error_code);
        w.string(&self.error_string);
    }
}

/// FollowJointTrajectory feedback.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FjtFeedback {
    pub header: Header,
    pub joint_names: Vec<String>,
    pub desired: JointTrajectoryPoint,
    pub actual: JointTrajectoryPoint,
    pub error: JointTrajectoryPoint,
    pub multi_dof_joint_names: Vec<String>,
    pub multi_dof_desired: MultiDofPoint,
    pub multi_dof_actual: MultiDofPoint,
    pub multi_dof_error: MultiDofPoint,
}

impl RosMessage for FjtFeedback {
    const TYPE_NAME: &'static str = "control_msgs/action/FollowJointTrajectory_Feedback";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            header: Header::read(r)?,
            joint_names: r.strings("joint_names")?,
            desired: JointTrajectoryPoint::read(r)?,
            actual: JointTrajectoryPoint::read(r)?,
            error: JointTrajectoryPoint::read(r)?,
            multi_dof_joint_names: r.strings("multi_dof_joint_names")?,
            multi_dof_desired: MultiDofPoint::read(r)?,
            multi_dof_actual: MultiDofPoint::read(r)?,
            multi_dof_error: MultiDofPoint::read(r)?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.strings(&self.joint_names);
        self.desired.write(w);
        self.actual.write(w);
        self.error.write(w);
        w.strings(&self.multi_dof_joint_names);
        self.multi_dof_desired.write(w);
        self.multi_dof_actual.write(w);
        self.multi_dof_error.write(w);
    }
}

/// action_msgs/GoalInfo.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GoalInfo {
    pub goal_id: GoalId,
    pub stamp: Time,
}

impl GoalInfo {
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            goal_id: r.u8_array("goal_info.goal_id")?,
            stamp: Time::read(r, "goal_info.stamp")?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        w.raw(&self.goal_id);
        self.stamp.write(w);
    }
}

/// `<action>/_action/send_goal` request.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SendGoalRequest {
    pub goal_id: GoalId,
    pub goal: FjtGoal,
}

impl RosMessage for SendGoalRequest {
    const TYPE_NAME: &'static str = "control_msgs/action/FollowJointTrajectory_SendGoal_Request";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            goal_id: r.u8_array("goal_id")?,
            goal: FjtGoal::read(r)?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        w.raw(&self.goal_id);
        self.goal.write(w);
    }
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct SendGoalResponse {
    pub accepted: bool,
    pub stamp: Time,
}

impl RosMessage for SendGoalResponse {
    const TYPE_NAME: &'static str = "control_msgs/action/FollowJointTrajectory_SendGoal_Response";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            accepted: r.bool("accepted")?,
            stamp: Time::read(r, "stamp")?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        w.bool(self.accepted);
        self.stamp.write(w);
    }
}

/// `<action>/_action/get_result` request.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GetResultRequest {
    pub goal_id: GoalId,
}

impl RosMessage for GetResultRequest {
    const TYPE_NAME: &'static str = "control_msgs/action/FollowJointTrajectory_GetResult_Request";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            goal_id: r.u8_array("goal_id")?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        w.raw(&self.goal_id);
    }
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct GetResultResponse {
    pub status: i8,
    pub result: FjtResult,
}

impl RosMessage for GetResultResponse {
    const TYPE_NAME: &'static str = "control_msgs/action/FollowJointTrajectory_GetResult_Response";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            status: r.i8("status")?,
            result: FjtResult::read(r)?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        w.i8(self.status);
        self.result.write(w);
    }
}

/// `<action>/_action/cancel_goal` request (action_msgs/srv/CancelGoal).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CancelGoalRequest {
    pub goal_info: GoalInfo,
}

impl RosMessage for CancelGoalRequest {
    const TYPE_NAME: &'static str = "action_msgs/srv/CancelGoal_Request";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            goal_info: GoalInfo::read(r)?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        self.goal_info.write(w);
    }
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct CancelGoalResponse {
    /// 0 none, 1 rejected, 2 unknown goal id, 3 goal terminated.
    pub return_code: i8,
    pub goals_canceling: Vec<GoalInfo>,
}

impl RosMessage for CancelGoalResponse {
    const TYPE_NAME: &'static str = "action_msgs/srv/CancelGoal_Response";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            return_code: r.i8("return_code")?,
            goals_canceling: r.seq("goals_canceling", 24, GoalInfo::read)?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        w.i8(self.return_code);
        write_seq(w, &self.goals_canceling, GoalInfo::write);
    }
}

/// `<action>/_action/feedback` topic.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FeedbackMessage {
    pub goal_id: GoalId,
    pub feedback: FjtFeedback,
}

impl RosMessage for FeedbackMessage {
    const TYPE_NAME: &'static str = "control_msgs/action/FollowJointTrajectory_FeedbackMessage";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            goal_id: r.u8_array("goal_id")?,
            feedback: FjtFeedback::read(r)?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        w.raw(&self.goal_id);
        self.feedback.write(w);
    }
}

/// action_msgs/GoalStatus.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GoalStatus {
    pub goal_info: GoalInfo,
    pub status: i8,
}

/// `<action>/_action/status` topic (action_msgs/msg/GoalStatusArray).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GoalStatusArray {
    pub status_list: Vec<GoalStatus>,
}

impl RosMessage for GoalStatusArray {
    const TYPE_NAME: &'static str = "action_msgs/msg/GoalStatusArray";
    fn read(r: &mut CdrReader) -> Result<Self, Error> {
        Ok(Self {
            status_list: r.seq("status_list", 25, |r| {
                Ok(GoalStatus {
                    goal_info: GoalInfo::read(r)?,
                    status: r.i8("status")?,
                })
            })?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        w.u32(self.status_list.len() as u32);
        for s in &self.status_list {
            s.goal_info.write(w);
            w.i8(s.status);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn goal() -> FjtGoal {
        FjtGoal {
            trajectory: JointTrajectory {
                header: Header::default(),
                joint_names: vec!["j1".into(), "j2".into()],
                points: vec![JointTrajectoryPoint {
                    positions: vec![0.1, -0.2],
                    velocities: vec![0.0, 0.0],
                    time_from_start: Duration::from_secs_f64(2.5),
                    ..Default::default()
                }],
            },
            multi_dof_trajectory: MultiDofTrajectory {
                joint_names: vec!["base".into()],
                points: vec![MultiDofPoint {
                    transforms: vec![[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]],
                    velocities: vec![[1.0; 6]],
                    ..Default::default()
                }],
                ..Default::default()
            },
            path_tolerance: vec![],
            component_path_tolerance: vec![JointComponentTolerance {
                joint_name: "base".into(),
                component: 2,
                position: 0.1,
                ..Default::default()
            }],
            goal_tolerance: vec![JointTolerance {
                name: "j1".into(),
                position: 0.005,
                ..Default::default()
            }],
            component_goal_tolerance: vec![],
            goal_time_tolerance: Duration::from_secs_f64(1.0),
        }
    }

    /// Every message in a form with all sequences non-empty, as payloads.
    pub(crate) fn samples() -> Vec<Vec<u8>> {
        let info = GoalInfo {
            goal_id: [7; 16],
            stamp: Time { sec: 3, nanosec: 4 },
        };
        vec![
            goal().encode(),
            SendGoalRequest {
                goal_id: [1; 16],
                goal: goal(),
            }
            .encode(),
            SendGoalResponse {
                accepted: true,
                stamp: Time { sec: 1, nanosec: 2 },
            }
            .encode(),
            GetResultRequest { goal_id: [2; 16] }.encode(),
            GetResultResponse {
                status: status::ABORTED,
                result: FjtResult {
                    error_code: error_code::PATH_TOLERANCE_VIOLATED,
                    error_string: "joint j1".into(),
                },
            }
            .encode(),
            CancelGoalRequest {
                goal_info: info.clone(),
            }
            .encode(),
            CancelGoalResponse {
                return_code: 0,
                goals_canceling: vec![info.clone()],
            }
            .encode(),
            FeedbackMessage {
                goal_id: [3; 16],
                feedback: FjtFeedback {
                    joint_names: vec!["j1".into()],
                    actual: JointTrajectoryPoint {
                        positions: vec![0.5],
                        ..Default::default()
                    },
                    ..Default::default()
                },
            }
            .encode(),
            GoalStatusArray {
                status_list: vec![GoalStatus {
                    goal_info: info,
                    status: status::EXECUTING,
                }],
            }
            .encode(),
        ]
    }

    #[test]
    fn every_action_type_round_trips() {
        let s = samples();
        assert_eq!(FjtGoal::decode(&s[0]).unwrap(), goal());
        let r = SendGoalRequest::decode(&s[1]).unwrap();
        assert_eq!(r.goal, goal());
        assert_eq!(r.goal_id, [1; 16]);
        assert!(SendGoalResponse::decode(&s[2]).unwrap().accepted);
        assert_eq!(GetResultRequest::decode(&s[3]).unwrap().goal_id, [2; 16]);
        let g = GetResultResponse::decode(&s[4]).unwrap();
        assert_eq!((g.status, g.result.error_code), (6, -4));
        assert_eq!(g.result.error_string, "joint j1");
        assert_eq!(
            CancelGoalRequest::decode(&s[5]).unwrap().goal_info.goal_id,
            [7; 16]
        );
        assert_eq!(
            CancelGoalResponse::decode(&s[6])
                .unwrap()
                .goals_canceling
                .len(),
            1
        );
        assert_eq!(
            FeedbackMessage::decode(&s[7])
                .unwrap()
                .feedback
                .actual
                .positions,
            vec![0.5]
        );
        assert_eq!(
            GoalStatusArray::decode(&s[8]).unwrap().status_list[0].status,
            2
        );
        for p in &s {
            // Re-encoding what was decoded gives the same bytes (one canonical layout).
            let check = |b: Vec<u8>| assert_eq!(&b, p);
            match s.iter().position(|q| q == p).unwrap() {
                0 => check(FjtGoal::decode(p).unwrap().encode()),
                8 => check(GoalStatusArray::decode(p).unwrap().encode()),
                _ => {}
            }
        }
    }

    #[test]
    fn every_prefix_and_corruption_is_an_error_or_a_value_never_a_panic() {
        let mut state = 99u64;
        for p in samples() {
            let all = |q: &[u8]| {
                let _ = (
                    FjtGoal::decode(q),
                    SendGoalRequest::decode(q),
                    SendGoalResponse::decode(q),
                    GetResultRequest::decode(q),
                    GetResultResponse::decode(q),
                    CancelGoalRequest::decode(q),
                    CancelGoalResponse::decode(q),
                    FeedbackMessage::decode(q),
                    GoalStatusArray::decode(q),
                );
            };
            for cut in 0..p.len() {
                all(&p[..cut]);
            }
            for _ in 0..300 {
                let mut q = p.clone();
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let i = 4 + (state >> 33) as usize % (q.len() - 4).max(1);
                if i < q.len() {
                    q[i] = (state >> 17) as u8;
                }
                all(&q);
            }
        }
        // A strict prefix of a goal never decodes to a goal.
        let g = goal().encode();
        for cut in 0..g.len() - 1 {
            assert!(FjtGoal::decode(&g[..cut]).is_err(), "prefix {cut}");
        }
    }
}
