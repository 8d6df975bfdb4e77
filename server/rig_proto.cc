#include "server/rig_proto.h"

#include <cmath>

namespace excaview::server {

v1::Rig RigToProto(const scene::Rig& rig, const scene::MachineModel& machine, std::int64_t max_message_bytes,
                   std::int64_t max_image_bytes) {
  v1::Rig out;
  out.set_name(rig.path.stem().string());
  out.set_machine(machine.robot_name());
  for (const scene::RigCamera& cam : rig.cameras) {
    v1::RigCamera* c = out.add_cameras();
    c->set_id(cam.id);
    c->set_width(cam.model.width());
    c->set_height(cam.model.height());
    c->set_model(cam.model_kind);
  }
  auto add_joint = [&](const scene::UrdfJoint& j, bool required) {
    v1::RigJoint* p = out.add_joints();
    p->set_name(j.name);
    switch (j.type) {
      case scene::JointType::kRevolute: p->set_type(v1::JOINT_TYPE_REVOLUTE); break;
      case scene::JointType::kContinuous: p->set_type(v1::JOINT_TYPE_CONTINUOUS); break;
      case scene::JointType::kPrismatic: p->set_type(v1::JOINT_TYPE_PRISMATIC); break;
      case scene::JointType::kFixed: break;
    }
    if (j.type != scene::JointType::kContinuous) {
      p->set_lower(j.lower);
      p->set_upper(j.upper);
    }
    p->set_required(required);
  };
  for (const scene::UrdfJoint& j : machine.actuated_joints()) add_joint(j, true);
  for (const scene::UrdfJoint& j : machine.passive_joints()) add_joint(j, false);
  if (rig.rgbd) {
    const scene::RgbdSensor& r = *rig.rgbd;
    v1::RgbdSensor* p = out.add_rgbd_sensors();
    p->set_id(r.id);
    p->set_width(r.intrinsics.width);
    p->set_height(r.intrinsics.height);
    p->set_fx_px(r.intrinsics.fx);
    p->set_fy_px(r.intrinsics.fy);
    p->set_cx_px(r.intrinsics.cx);
    p->set_cy_px(r.intrinsics.cy);
    p->set_parent_link(r.link);
    p->set_min_depth_mm(static_cast<int>(std::lround(r.min_depth_m * 1000.0)));
    p->set_max_depth_mm(static_cast<int>(std::lround(r.max_depth_m * 1000.0)));
  }
  out.set_swing_joint(machine.swing_joint());
  out.set_joint_limit_tolerance(rig.machine.limit_tolerance_rad);
  out.mutable_limits()->set_max_message_bytes(max_message_bytes);
  out.mutable_limits()->set_max_image_bytes(max_image_bytes);
  return out;
}

}  // namespace excaview::server
