// THROWAWAY: orthographic views of the posed zx200 to look at. Not to be committed.
#include <algorithm>
#include <map>
#include <tuple>
#include <iostream>
#include <random>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include "scene/machine_model.h"
#include "test_util.h"
namespace excaview::scene {
TEST(Look, Views) {
  MachineOptions options;
  options.urdf = testing::Zx200Urdf();
  auto model = MachineModel::Load(options);
  ASSERT_TRUE(model.ok());
  for (int view = 0; view < 3; ++view) {
    JointAngles pose = model->NeutralPose();
    if (view == 2) pose = {{"swing_joint", 0.6}, {"boom_joint", -0.3}, {"arm_joint", 1.2}, {"bucket_joint", 1.0}};
    auto frames = model->UpperFromLinks(pose);
    const double swing = pose["swing_joint"];
    const int W = 1000, H = 700; const double s = 80;  // px per m
    cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
    struct Tri { double depth; std::vector<cv::Point> pts; cv::Scalar color; };
    std::vector<Tri> tris;
    for (size_t i = 0; i < model->links().size(); ++i) {
      const auto& mesh = model->links()[i].visual;
      if (mesh.empty()) continue;
      Eigen::Isometry3d base_from_link = MachineModel::BaseFromUpper(swing) * frames[i];
      for (size_t t = 0; t < mesh.indices.size(); t += 3) {
        Eigen::Vector3d p[3]; Eigen::Vector2f uv = Eigen::Vector2f::Zero();
        for (int k = 0; k < 3; ++k) { p[k] = base_from_link * mesh.positions[mesh.indices[t + k]].cast<double>(); uv += mesh.uvs[mesh.indices[t + k]] / 3; }
        Eigen::Vector3d n = (p[1] - p[0]).cross(p[2] - p[0]).normalized();
        cv::Vec3b c = mesh.texture->rgb.at<cv::Vec3b>(std::clamp(int((1 - uv.y()) * 2048), 0, 2047), std::clamp(int(uv.x() * 2048), 0, 2047));
        double shade = 0.4 + 0.6 * std::abs(n.dot(Eigen::Vector3d(0.3, -0.5, 0.8).normalized()));
        Tri tri; tri.color = cv::Scalar(c[2] * shade, c[1] * shade, c[0] * shade);
        for (int k = 0; k < 3; ++k) {
          // view 0/2: side from -y (x right, z up); view 1: top (x right, y up)
          double u = p[k].x(), v = view == 1 ? p[k].y() : p[k].z();
          tri.pts.emplace_back(int(W / 2 + u * s - 150), int(H - 60 - v * s - (view == 1 ? 250 : 0)));
        }
        tri.depth = view == 1 ? (p[0].z() + p[1].z() + p[2].z()) : -(p[0].y() + p[1].y() + p[2].y());
        tris.push_back(tri);
      }
    }
    std::sort(tris.begin(), tris.end(), [&](const Tri& a, const Tri& b) { return view == 1 ? a.depth < b.depth : a.depth > b.depth; });
    for (auto& t : tris) cv::fillConvexPoly(img, t.pts, t.color, cv::LINE_AA);
    cv::line(img, {0, H - 60}, {W, H - 60}, {0, 0, 255});
    cv::line(img, {W / 2 - 150, 0}, {W / 2 - 150, H}, {255, 0, 0});
    cv::imwrite("/tmp/zx200_view" + std::to_string(view) + ".png", img);
  }
}
}
namespace excaview::scene {
TEST(Look, OccluderAllLinks) {
  MachineOptions options;
  options.urdf = testing::Zx200Urdf();
  auto model = MachineModel::Load(options);
  for (const auto& link : model->links()) {
    if (link.visual.empty()) continue;
    // boundary edges after weld
    std::map<std::tuple<long,long,long>, int> wid; std::vector<int> id(link.visual.positions.size());
    for (size_t i = 0; i < id.size(); ++i) { auto& v = link.visual.positions[i]; id[i] = wid.emplace(std::make_tuple(std::lround(v.x()*1e4), std::lround(v.y()*1e4), std::lround(v.z()*1e4)), (int)wid.size()).first->second; }
    std::map<std::pair<int,int>, std::vector<std::pair<size_t,size_t>>> edges;
    for (size_t t = 0; t < link.visual.indices.size(); t += 3) for (int k = 0; k < 3; ++k) { size_t a = link.visual.indices[t+k], b = link.visual.indices[t+(k+1)%3]; edges[{std::min(id[a],id[b]), std::max(id[a],id[b])}].push_back({a,b}); }
    auto boundary_dist = [&](const Eigen::Vector3f& q) { float best = 1e9; for (auto& [k, l] : edges) if (l.size() == 1) { auto a = link.visual.positions[l[0].first], b = link.visual.positions[l[0].second]; float t = std::clamp((q-a).dot(b-a)/(b-a).squaredNorm(), 0.f, 1.f); best = std::min(best, (a + t*(b-a) - q).norm()); } return best; };
    auto nonmanifold_dist = [&](const Eigen::Vector3f& q) { float best = 1e9; for (auto& [k, l] : edges) if (l.size() > 2) { auto a = link.visual.positions[l[0].first], b = link.visual.positions[l[0].second]; float t = std::clamp((q-a).dot(b-a)/(b-a).squaredNorm(), 0.f, 1.f); best = std::min(best, (a + t*(b-a) - q).norm()); } return best; };
    std::mt19937 random(7);
    std::uniform_int_distribution<size_t> pick(0, link.visual.num_triangles() - 1);
    std::uniform_real_distribution<float> unit(0, 1);
    std::normal_distribution<float> g;
    int rays = 0, enclosed = 0, half = 0;
    for (int i = 0; i < 3000; ++i) {
      const std::uint32_t* tri = &link.visual.indices[3 * pick(random)];
      float a = unit(random), b = unit(random);
      if (a + b > 1) a = 1 - a, b = 1 - b;
      Eigen::Vector3f target = link.visual.positions[tri[0]] + a * (link.visual.positions[tri[1]] - link.visual.positions[tri[0]]) + b * (link.visual.positions[tri[2]] - link.visual.positions[tri[0]]);
      Eigen::Vector3f d = Eigen::Vector3f(g(random), g(random), g(random)).normalized();
      Eigen::Vector3f o = target - 20 * d;
      float tv = testing::FirstHit(link.visual, o, d);
      if (!std::isfinite(tv)) continue;
      ++rays;
      float to = testing::FirstHit(link.occluder, o, d);
      if (to <= tv) ++enclosed;
      else {
        Eigen::Vector3f hit = o + tv * d;
        printf("  miss at %.3f %.3f %.3f  tv %.3f to %.3f  dist-to-occ %.4f boundary %.3f nonmanifold %.3f\n", hit.x(), hit.y(), hit.z(), tv, to, testing::DistanceToMesh(link.occluder, hit), boundary_dist(hit), nonmanifold_dist(hit));
      }
      if (to <= tv - 0.05f) ++half;
    }
    auto b = link.occluder.Bounds(); auto v = link.visual.Bounds();
    printf("%s: %d rays %d enclosed %d half\n", link.name.c_str(), rays, enclosed, half);
    std::cout << "  grow min " << (v.min() - b.min()).transpose() << " max " << (b.max() - v.max()).transpose() << "\n";
  }
}
}
namespace excaview::scene {
TEST(Look, BoomSpot) {
  MachineOptions options;
  options.urdf = testing::Zx200Urdf();
  auto model = MachineModel::Load(options);
  const auto& vis = model->links()[model->LinkIndex("boom_link")].visual;
  Eigen::Vector3f q(4.427, -0.165, 2.849);
  for (size_t t = 0; t < vis.indices.size(); t += 3) {
    TriangleMesh one; one.positions = {vis.positions[vis.indices[t]], vis.positions[vis.indices[t+1]], vis.positions[vis.indices[t+2]]}; one.indices = {0,1,2};
    float dd = testing::DistanceToMesh(one, q);
    if (dd < 0.01) {
      Eigen::Vector3f n = (one.positions[1]-one.positions[0]).cross(one.positions[2]-one.positions[0]);
      printf("tri %zu dist %.4f area %.5f n %.3f %.3f %.3f\n", t/3, dd, 0.5*n.norm(), n.normalized().x(), n.normalized().y(), n.normalized().z());
      for (int k=0;k<3;++k) printf("   v %.4f %.4f %.4f\n", one.positions[k].x(), one.positions[k].y(), one.positions[k].z());
    }
  }
}
}
namespace excaview::scene {
TEST(Look, BoomVertex) {
  MachineOptions options;
  options.urdf = testing::Zx200Urdf();
  auto model = MachineModel::Load(options);
  const auto& vis = model->links()[model->LinkIndex("boom_link")].visual;
  for (Eigen::Vector3f q : {Eigen::Vector3f(4.4545, -0.1662, 3.0555), Eigen::Vector3f(4.3844, -0.1657, 2.7159), Eigen::Vector3f(4.5080, -0.1653, 2.7612)}) {
    printf("vertex %.4f %.4f %.4f\n", q.x(), q.y(), q.z());
    for (size_t t = 0; t < vis.indices.size(); t += 3) {
      int hit = -1;
      for (int k = 0; k < 3; ++k) if ((vis.positions[vis.indices[t + k]] - q).norm() < 2e-4) hit = k;
      if (hit < 0) continue;
      Eigen::Vector3f p0 = vis.positions[vis.indices[t]], p1 = vis.positions[vis.indices[t+1]], p2 = vis.positions[vis.indices[t+2]];
      Eigen::Vector3f n = (p1-p0).cross(p2-p0);
      printf("  tri %zu area %.5f n %.3f %.3f %.3f\n", t/3, 0.5*n.norm(), n.normalized().x(), n.normalized().y(), n.normalized().z());
    }
  }
  const auto& occ = model->links()[model->LinkIndex("boom_link")].occluder;
  for (Eigen::Vector3f q : {Eigen::Vector3f(4.4545, -0.1662, 3.0555), Eigen::Vector3f(4.3844, -0.1657, 2.7159), Eigen::Vector3f(4.5080, -0.1653, 2.7612)}) {
    for (auto& p : occ.positions) if ((p - q).norm() < 0.45) printf("  occ near %.4f %.4f %.4f: %.4f %.4f %.4f  d %.3f\n", q.x(), q.y(), q.z(), p.x(), p.y(), p.z(), (p-q).norm());
  }
}
}
