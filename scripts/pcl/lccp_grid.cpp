// PCL 1.13 SupervoxelClustering + LCCPSegmentation over a grid of LCCP's parameters, for
// scripts/quality_protocol.py. PCL is not a dependency of lt-warehouse; this is an optional comparison.
//
// Build (Debian: apt-get install libpcl-dev):
//   g++ -O2 -std=c++17 lccp_grid.cpp -o lccp_grid -I/usr/include/pcl-1.13 -I/usr/include/eigen3 \
//     -lpcl_segmentation -lpcl_io -lpcl_common -lpcl_octree -lpcl_kdtree -lpcl_search -lpcl_features -lpcl_filters
// Run: lccp_grid in.pcd out_prefix seed_resolution
// Writes one label per input point, one per line (LCCP's label numbers may differ between runs, its segments do
// not): out_prefix_sv.txt (supervoxels, 0 = none) and
// out_prefix_c<tolerance>_k<k-factor>_s<smoothness>.txt (LCCP, relabelled supervoxel cloud) for concavity
// tolerance 5/10/15/20/30 deg, k-factor 0/1, smoothness check off/on. Supervoxels: voxel 0.015 m, colour
// 0.2, spatial 0.4, normal 1.0, no single-camera transform (the thesis's values). LCCP otherwise as PCL's
// pcl_example_lccp_segmentation: sanity check off, smoothness (0.015, seed, 0.1), minimum segment size 0.
#include <pcl/segmentation/lccp_segmentation.h>

#include <iostream>

#include "thesis_supervoxels.h"

int main(int argc, char** argv) {
  if (argc != 4) {
    std::cerr << "usage: lccp_grid in.pcd out_prefix seed_resolution\n";
    return 2;
  }
  const pcl::PointCloud<PointT>::Ptr cloud = load_cloud(argv[1]);
  const std::string prefix = argv[2];
  const float seed = std::stof(argv[3]);

  pcl::SupervoxelClustering<PointT> sv(kThesisVoxelResolution, seed);
  SupervoxelMap clusters;
  extract_thesis_supervoxels(sv, cloud, clusters);
  std::multimap<std::uint32_t, std::uint32_t> adjacency;
  sv.getSupervoxelAdjacency(adjacency);
  const pcl::PointCloud<pcl::PointXYZL>::Ptr sv_labeled = sv.getLabeledCloud();
  write_lines(prefix + "_sv.txt", labels_of(*sv_labeled));

  for (const int tolerance : {5, 10, 15, 20, 30})
    for (const int k : {0, 1})
      for (const int smooth : {0, 1}) {
        pcl::LCCPSegmentation<PointT> lccp;
        lccp.setConcavityToleranceThreshold(static_cast<float>(tolerance));
        lccp.setSanityCheck(false);
        lccp.setSmoothnessCheck(smooth == 1, 0.015f, seed, 0.1f);
        lccp.setKFactor(k);
        lccp.setInputSupervoxels(clusters, adjacency);
        lccp.setMinSegmentSize(0);
        lccp.segment();
        pcl::PointCloud<pcl::PointXYZL>::Ptr labeled = sv_labeled->makeShared();
        lccp.relabelCloud(*labeled);
        write_lines(prefix + "_c" + std::to_string(tolerance) + "_k" + std::to_string(k) + "_s" +
                        std::to_string(smooth) + ".txt",
                    labels_of(*labeled));
      }
  std::cerr << argv[1] << " seed " << seed << ": " << clusters.size() << " supervoxels\n";
  return 0;
}
