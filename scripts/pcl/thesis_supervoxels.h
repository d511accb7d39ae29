// Shared by the PCL programs in this folder: PCL 1.13's SupervoxelClustering with the thesis's parameters
// (Table 4.4: voxel 0.015 m, colour 0.2, spatial 0.4, normal 1.0; no single-camera transform), the PCD loader
// and an atomic writer of one value per line.
#pragma once

#include <pcl/io/pcd_io.h>
#include <pcl/segmentation/supervoxel_clustering.h>

#include <cstdint>
#include <cstdio>
#include <fstream>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

using PointT = pcl::PointXYZRGBA;
using SupervoxelMap = std::map<std::uint32_t, pcl::Supervoxel<PointT>::Ptr>;

constexpr float kThesisVoxelResolution = 0.015f;

inline pcl::PointCloud<PointT>::Ptr load_cloud(const std::string& path) {
  pcl::PointCloud<PointT>::Ptr cloud(new pcl::PointCloud<PointT>);
  if (pcl::io::loadPCDFile<PointT>(path, *cloud) < 0) throw std::runtime_error("cannot read " + path);
  return cloud;
}

// Runs `sv` (constructed as SupervoxelClustering<PointT>(kThesisVoxelResolution, seed)) on `cloud` with the
// thesis's importances.
inline void extract_thesis_supervoxels(pcl::SupervoxelClustering<PointT>& sv,
                                       const pcl::PointCloud<PointT>::Ptr& cloud, SupervoxelMap& clusters) {
  sv.setUseSingleCameraTransform(false);
  sv.setInputCloud(cloud);
  sv.setColorImportance(0.2f);
  sv.setSpatialImportance(0.4f);
  sv.setNormalImportance(1.0f);
  sv.extract(clusters);
}

// Written to path.tmp and renamed, so that an interrupted run leaves no partial file for a rerun to trust.
inline void write_lines(const std::string& path, const std::vector<std::uint32_t>& values) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp);
    for (const std::uint32_t v : values) out << v << "\n";
    if (!out) throw std::runtime_error("cannot write " + tmp);
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) throw std::runtime_error("cannot rename " + tmp);
}

inline std::vector<std::uint32_t> labels_of(const pcl::PointCloud<pcl::PointXYZL>& cloud) {
  std::vector<std::uint32_t> out;
  out.reserve(cloud.size());
  for (const auto& p : cloud.points) out.push_back(p.label);
  return out;
}
