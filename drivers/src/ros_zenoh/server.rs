//! The robot side of a cell over zenoh, for any `Robot` and `Camera`: joint states, a
//! FollowJointTrajectory action server (goal, result, cancel, feedback at 10 Hz, status) and
//! the camera topics. `hydra sim-node` serves the simulated cell with it; tests use it as the
//! far end of the drivers.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::Notify;
use tokio::task::JoinHandle;

use super::camera::CameraTopics;
use super::node::{Handle, Node};
use super::robot::{RobotTopics, CANCEL_GOAL, GET_RESULT, SEND_GOAL};
use crate::action::{
    error_code, status, CancelGoalRequest, CancelGoalResponse, FeedbackMessage, FjtFeedback,
    FjtResult, GetResultRequest, GetResultResponse, GoalId, GoalInfo, GoalStatus, GoalStatusArray,
    SendGoalRequest, SendGoalResponse,
};
use crate::msg::{CameraInfo, CompressedImage, Image, JointState, JointTrajectoryPoint, Time};
use crate::{Camera, Error, ImageData, MoveOutcome, Robot, Tolerances};

/// Stops serving when dropped.
pub struct Served {
    _handles: Vec<Handle>,
    tasks: Vec<JoinHandle<()>>,
}

impl Drop for Served {
    fn drop(&mut self) {
        self.tasks.iter().for_each(|t| t.abort());
    }
}

struct Goal {
    info: GoalInfo,
    status: i8,
    result: Option<FjtResult>,
}

#[derive(Default)]
struct Goals {
    map: HashMap<GoalId, Goal>,
    done: Arc<Notify>,
}

impl Goals {
    fn array(&self) -> GoalStatusArray {
        GoalStatusArray {
            status_list: self
                .map
                .values()
                .map(|g| GoalStatus {
                    goal_info: g.info.clone(),
                    status: g.status,
                })
                .collect(),
        }
    }
}

/// Serves `robot` under `topics` (joint states and the action).
pub async fn serve_robot<R: Robot + 'static>(
    node: &Arc<Node>,
    robot: Arc<R>,
    topics: &RobotTopics,
) -> Result<Served, Error> {
    let action = topics.action.trim_end_matches('/').to_string();
    let js_pub = node.publisher::<JointState>(&topics.joint_states).await?;
    let status_pub = Arc::new(
        node.publisher::<GoalStatusArray>(&format!("{action}/_action/status"))
            .await?,
    );
    let fb_pub = Arc::new(
        node.publisher::<FeedbackMessage>(&format!("{action}/_action/feedback"))
            .await?,
    );
    let goals = Arc::new(Mutex::new(Goals::default()));
    let mut tasks = Vec::new();
    let mut rx = robot.joint_states();
    tasks.push(tokio::spawn(async move {
        while rx.changed().await.is_ok() {
            let js = rx.borrow_and_update().clone();
            if let Err(e) = js_pub.put(&js).await {
                tracing::warn!("joint states: {e}");
            }
        }
    }));
    let publish_status = {
        let goals = goals.clone();
        let status_pub = status_pub.clone();
        move || {
            let a = goals.lock().expect("goals").array();
            let p = status_pub.clone();
            tokio::spawn(async move {
                let _ = p.put(&a).await;
            });
        }
    };
    let names = robot.joint_names();
    let (g, r, ps, fb) = (
        goals.clone(),
        robot.clone(),
        publish_status.clone(),
        fb_pub.clone(),
    );
    let send = node
        .serve(
            &format!("{action}/_action/send_goal"),
            SEND_GOAL,
            move |req: SendGoalRequest| {
                let (goals, robot, names, ps, fb) =
                    (g.clone(), r.clone(), names.clone(), ps.clone(), fb.clone());
                async move {
                    let stamp = Time::now();
                    let plan = check_goal(&req, &names);
                    let accepted = plan.is_ok();
                    goals.lock().expect("goals").map.insert(
                        req.goal_id,
                        Goal {
                            info: GoalInfo {
                                goal_id: req.goal_id,
                                stamp,
                            },
                            status: if accepted {
                                status::EXECUTING
                            } else {
                                status::ABORTED
                            },
                            result: match &plan {
                                Ok(_) => None,
                                Err(e) => Some(FjtResult {
                                    error_code: error_code::INVALID_JOINTS,
                                    error_string: e.clone(),
                                }),
                            },
                        },
                    );
                    ps();
                    if let Ok((target, duration, tol)) = plan {
                        tokio::spawn(execute(
                            robot,
                            goals,
                            req.goal_id,
                            target,
                            duration,
                            tol,
                            ps,
                            fb,
                        ));
                    }
                    Ok(SendGoalResponse { accepted, stamp })
                }
            },
        )
        .await?;
    let g = goals.clone();
    let result = node
        .serve(
            &format!("{action}/_action/get_result"),
            GET_RESULT,
            move |req: GetResultRequest| {
                let goals = g.clone();
                async move {
                    loop {
                        let done = {
                            let g = goals.lock().expect("goals");
                            let notified = g.done.clone();
                            match g.map.get(&req.goal_id) {
                                None => {
                                    return Ok(GetResultResponse {
                                        status: status::UNKNOWN,
                                        result: FjtResult::default(),
                                    })
                                }
                                Some(x) if x.result.is_some() => {
                                    return Ok(GetResultResponse {
                                        status: x.status,
                                        result: x.result.clone().expect("checked"),
                                    })
                                }
                                Some(_) => notified,
                            }
                        };
                        let _ =
                            tokio::time::timeout(Duration::from_millis(100), done.notified()).await;
                    }
                }
            },
        )
        .await?;
    let (g, r, ps) = (goals.clone(), robot.clone(), publish_status.clone());
    let cancel = node
        .serve(
            &format!("{action}/_action/cancel_goal"),
            CANCEL_GOAL,
            move |req: CancelGoalRequest| {
                let (goals, robot, ps) = (g.clone(), r.clone(), ps.clone());
                async move {
                    let all = req.goal_info.goal_id == [0; 16];
                    let canceling: Vec<GoalInfo> = {
                        let mut g = goals.lock().expect("goals");
                        g.map
                            .values_mut()
                            .filter(|x| {
                                (all || x.info.goal_id == req.goal_info.goal_id)
                                    && x.result.is_none()
                            })
                            .map(|x| {
                                x.status = status::CANCELING;
                                x.info.clone()
                            })
                            .collect()
                    };
                    if !canceling.is_empty() {
                        robot.stop().await?;
                    }
                    ps();
                    Ok(CancelGoalResponse {
                        return_code: if canceling.is_empty() { 2 } else { 0 },
                        goals_canceling: canceling,
                    })
                }
            },
        )
        .await?;
    Ok(Served {
        _handles: vec![send, result, cancel],
        tasks,
    })
}

/// The goal's target in the robot's joint order, its duration and tolerances.
fn check_goal(
    req: &SendGoalRequest,
    names: &[String],
) -> Result<(Vec<f64>, Duration, Tolerances), String> {
    let t = &req.goal.trajectory;
    let last = t.points.last().ok_or("the trajectory has no points")?;
    if last.positions.len() != t.joint_names.len() {
        return Err("the last point's positions do not match joint_names".into());
    }
    let target = names
        .iter()
        .map(|n| {
            let i = t
                .joint_names
                .iter()
                .position(|m| m == n)
                .ok_or_else(|| format!("joint `{n}` is missing from the goal"))?;
            Ok(last.positions[i])
        })
        .collect::<Result<Vec<f64>, String>>()?;
    if t.joint_names.len() != names.len() {
        return Err(format!(
            "the goal names {:?}, the robot has {names:?}",
            t.joint_names
        ));
    }
    let mut tol = Tolerances::default();
    if let Some(p) = req
        .goal
        .goal_tolerance
        .iter()
        .map(|x| x.position)
        .filter(|&p| p > 0.0)
        .reduce(f64::min)
    {
        tol.position = p;
    }
    let gt = req.goal.goal_time_tolerance.as_secs_f64();
    if gt > 0.0 {
        tol.goal_time = gt;
    }
    Ok((
        target,
        Duration::from_secs_f64(last.time_from_start.as_secs_f64().max(0.0)),
        tol,
    ))
}

#[allow(clippy::too_many_arguments)]
async fn execute<R: Robot + 'static>(
    robot: Arc<R>,
    goals: Arc<Mutex<Goals>>,
    id: GoalId,
    target: Vec<f64>,
    duration: Duration,
    tol: Tolerances,
    publish_status: impl Fn(),
    fb: Arc<super::node::Publisher<FeedbackMessage>>,
) {
    let names = robot.joint_names();
    let rx = robot.joint_states();
    let t = target.clone();
    let feedback = tokio::spawn(async move {
        let mut every = tokio::time::interval(Duration::from_millis(100));
        loop {
            every.tick().await;
            let js = rx.borrow().clone();
            let actual = js
                .positions_of(&names)
                .unwrap_or_else(|| vec![f64::NAN; names.len()]);
            let msg = FeedbackMessage {
                goal_id: id,
                feedback: FjtFeedback {
                    header: js.header.clone(),
                    joint_names: names.clone(),
                    desired: JointTrajectoryPoint {
                        positions: t.clone(),
                        ..Default::default()
                    },
                    error: JointTrajectoryPoint {
                        positions: t.iter().zip(&actual).map(|(a, b)| a - b).collect(),
                        ..Default::default()
                    },
                    actual: JointTrajectoryPoint {
                        positions: actual,
                        ..Default::default()
                    },
                    ..Default::default()
                },
            };
            let _ = fb.put(&msg).await;
        }
    });
    let outcome = robot.move_to(&target, duration, &tol).await;
    feedback.abort();
    let mut g = goals.lock().expect("goals");
    let canceled = g
        .map
        .get(&id)
        .is_some_and(|x| x.status == status::CANCELING);
    let (st, code, text) = match outcome {
        _ if canceled => (
            status::CANCELED,
            error_code::SUCCESSFUL,
            "cancelled".to_string(),
        ),
        Ok(MoveOutcome::Reached) => (status::SUCCEEDED, error_code::SUCCESSFUL, String::new()),
        Ok(MoveOutcome::Aborted(why)) => {
            (status::ABORTED, error_code::PATH_TOLERANCE_VIOLATED, why)
        }
        Ok(MoveOutcome::TimedOut) => (
            status::ABORTED,
            error_code::GOAL_TOLERANCE_VIOLATED,
            "goal not reached within goal_time_tolerance".into(),
        ),
        Err(e) => (status::ABORTED, error_code::INVALID_GOAL, e.to_string()),
    };
    if let Some(x) = g.map.get_mut(&id) {
        x.status = st;
        x.result = Some(FjtResult {
            error_code: code,
            error_string: text,
        });
    }
    g.done.notify_waiters();
    drop(g);
    publish_status();
}

/// Serves `camera`'s frames on `topics` (depth, camera_info, colour raw or compressed as the
/// topic name says).
pub async fn serve_camera<C: Camera + 'static>(
    node: &Arc<Node>,
    camera: Arc<C>,
    topics: &CameraTopics,
) -> Result<Served, Error> {
    let depth = node.publisher::<Image>(&topics.depth).await?;
    let info = node.publisher::<CameraInfo>(&topics.camera_info).await?;
    let raw = match &topics.color {
        Some(c) if !c.ends_with("/compressed") => Some(node.publisher::<Image>(c).await?),
        _ => None,
    };
    let compressed = match &topics.color {
        Some(c) if c.ends_with("/compressed") => Some(node.publisher::<CompressedImage>(c).await?),
        _ => None,
    };
    let task = tokio::spawn(async move {
        loop {
            let f = match camera.next_frame().await {
                Ok(f) => f,
                Err(e) => {
                    tracing::warn!("camera: {e}");
                    tokio::time::sleep(Duration::from_millis(200)).await;
                    continue;
                }
            };
            // Colour first, so a frame is complete when its depth arrives.
            match (&f.color, &raw, &compressed) {
                (Some(ImageData::Raw(i)), Some(p), _) => {
                    let _ = p.put(i).await;
                }
                (Some(ImageData::Compressed(c)), _, Some(p)) => {
                    let _ = p.put(c).await;
                }
                (Some(ImageData::Raw(i)), None, Some(p)) => {
                    if let Ok(data) = crate::image_data::encode(i, "png", 90) {
                        let _ = p
                            .put(&CompressedImage {
                                header: i.header.clone(),
                                format: "png".into(),
                                data,
                            })
                            .await;
                    }
                }
                _ => {}
            }
            let _ = info.put(&f.camera_info).await;
            let _ = depth.put(&f.depth).await;
        }
    });
    Ok(Served {
        _handles: vec![],
        tasks: vec![task],
    })
}
