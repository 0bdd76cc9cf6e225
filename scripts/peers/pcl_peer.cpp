// PCL 1.13 peer for side-by-side figures (built and run by scripts/peers).
//   pcl_peer plane   FILE.pcd THRESHOLD ITERATIONS REPEATS
//   pcl_peer cluster FILE.pcd A B C D THRESHOLD TOLERANCE MIN MAX REPEATS
// plane:   SACSegmentation (SACMODEL_PLANE, SAC_RANSAC, optimised coefficients).
// cluster: drop points with |a x + b y + c z + d| / |(a,b,c)| <= THRESHOLD, then
//          kd-tree + EuclideanClusterExtraction (timed together).
// Prints one JSON object: the result and the median / min milliseconds.
#include <pcl/io/pcd_io.h>
#include <pcl/point_types.h>
#include <pcl/ModelCoefficients.h>
#include <pcl/segmentation/sac_segmentation.h>
#include <pcl/segmentation/extract_clusters.h>
#include <pcl/search/kdtree.h>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

using Cloud = pcl::PointCloud<pcl::PointXYZ>;

static double now_ms() {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

static void stats(std::vector<double> t, double &med, double &mn) {
  std::sort(t.begin(), t.end());
  med = t[t.size() / 2];
  mn = t[0];
}

int main(int argc, char **argv) {
  if (argc < 3) { std::fprintf(stderr, "usage: pcl_peer plane|cluster FILE ...\n"); return 2; }
  std::string mode = argv[1];
  Cloud::Ptr raw(new Cloud), cloud(new Cloud);
  if (pcl::io::loadPCDFile(argv[2], *raw) < 0) { std::fprintf(stderr, "cannot read %s\n", argv[2]); return 1; }
  for (const auto &p : raw->points)
    if (std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z)) cloud->push_back(p);
  if (mode == "plane" && argc == 6) {
    double thr = std::atof(argv[3]);
    int iters = std::atoi(argv[4]), reps = std::atoi(argv[5]);
    std::vector<double> t;
    pcl::ModelCoefficients coef;
    pcl::PointIndices inl;
    for (int r = 0; r < reps; ++r) {
      pcl::SACSegmentation<pcl::PointXYZ> seg;
      seg.setOptimizeCoefficients(true);
      seg.setModelType(pcl::SACMODEL_PLANE);
      seg.setMethodType(pcl::SAC_RANSAC);
      seg.setDistanceThreshold(thr);
      seg.setMaxIterations(iters);
      seg.setInputCloud(cloud);
      double t0 = now_ms();
      seg.segment(inl, coef);
      t.push_back(now_ms() - t0);
    }
    double med, mn;
    stats(t, med, mn);
    std::printf("{\"peer\":\"pcl\",\"op\":\"plane\",\"points\":%zu,\"plane\":[%.5f,%.5f,%.5f,%.5f],\"inliers\":%zu,\"ms_median\":%.3f,\"ms_min\":%.3f}\n",
                cloud->size(), coef.values[0], coef.values[1], coef.values[2], coef.values[3], inl.indices.size(), med, mn);
    return 0;
  }
  if (mode == "cluster" && argc == 12) {
    double a = std::atof(argv[3]), b = std::atof(argv[4]), c = std::atof(argv[5]), d = std::atof(argv[6]);
    double thr = std::atof(argv[7]), tol = std::atof(argv[8]);
    int mn_sz = std::atoi(argv[9]), mx_sz = std::atoi(argv[10]), reps = std::atoi(argv[11]);
    double nrm = std::sqrt(a * a + b * b + c * c);
    Cloud::Ptr rest(new Cloud);
    for (const auto &p : cloud->points)
      if (std::fabs(a * p.x + b * p.y + c * p.z + d) / nrm > thr) rest->push_back(p);
    std::vector<double> t;
    std::vector<pcl::PointIndices> clusters;
    for (int r = 0; r < reps; ++r) {
      clusters.clear();
      double t0 = now_ms();
      pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
      tree->setInputCloud(rest);
      pcl::EuclideanClusterExtraction<pcl::PointXYZ> ec;
      ec.setClusterTolerance(tol);
      ec.setMinClusterSize(mn_sz);
      ec.setMaxClusterSize(mx_sz);
      ec.setSearchMethod(tree);
      ec.setInputCloud(rest);
      ec.extract(clusters);
      t.push_back(now_ms() - t0);
    }
    double med, mn;
    stats(t, med, mn);
    std::printf("{\"peer\":\"pcl\",\"op\":\"cluster\",\"points_after_plane\":%zu,\"clusters\":[", rest->size());
    for (size_t i = 0; i < clusters.size(); ++i) std::printf("%s%zu", i ? "," : "", clusters[i].indices.size());
    std::printf("],\"ms_median\":%.3f,\"ms_min\":%.3f}\n", med, mn);
    return 0;
  }
  std::fprintf(stderr, "bad arguments\n");
  return 2;
}
