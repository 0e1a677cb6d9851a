// The OMPL half of the car comparison (benches/ompl/car.sh): OMPL 1.5's RRT*, Informed RRT* and
// BIT* in its Reeds–Shepp (or Dubins) state space on the tasks `car_tasks write` made.
//
// usage: car_harness TASKS_FILE [RUNS] [BUDGET_SECONDS] [PLANNERS=rrtstar,informed,bitstar]
//        car_harness MOTIONS_FILE REPEAT 0 motions   (times si->checkMotion over each start → goal)
//
// The validity checker is lodestar's exact footprint test in C++: the rectangle rasterised row by
// row, each row's cells summed from per-row prefix sums; off the map is invalid. Motions are
// checked by OMPL's discrete motion validator every 0.5 cells (OMPL's usual set-up; not
// conservative between the checked poses, unlike lodestar's, which checks a grown rectangle).
// Settings are OMPL's defaults otherwise. Each run records every improvement of the best cost
// (the intermediate-solution callback) and prints the CSV columns of `car_tasks run`.

#include <ompl/base/ProblemDefinition.h>
#include <ompl/base/SpaceInformation.h>
#include <ompl/base/objectives/PathLengthOptimizationObjective.h>
#include <ompl/base/spaces/DubinsStateSpace.h>
#include <ompl/base/spaces/ReedsSheppStateSpace.h>
#include <ompl/geometric/planners/informedtrees/BITstar.h>
#include <ompl/geometric/planners/rrt/InformedRRTstar.h>
#include <ompl/geometric/planners/rrt/RRTstar.h>
#include <ompl/util/Console.h>
#include <ompl/util/RandomNumbers.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

namespace ob = ompl::base;
namespace og = ompl::geometric;

struct Map {
    std::string family;
    int width = 0, height = 0;
    std::vector<unsigned> row_prefix;  // (width + 1) per row
};

struct Task {
    int map = 0;
    double sx, sy, st, gx, gy, gt;
};

struct Car {
    double length = 4, width = 2, radius = 8, resolution = 0.5;
    std::string reference = "centre", motion = "reeds-shepp";
};

static void fail(const std::string &why) {
    std::cerr << "car_harness: " << why << "\n";
    std::exit(2);
}

// lodestar's FootprintChecker::rectangle_free, margin 0.
class FootprintChecker : public ob::StateValidityChecker {
public:
    FootprintChecker(const ob::SpaceInformationPtr &si, const Map &map, const Car &car)
        : ob::StateValidityChecker(si), map_(map), car_(car) {}
    bool isValid(const ob::State *state) const override {
        const auto *s = state->as<ob::SE2StateSpace::StateType>();
        const double back = car_.reference == "centre" ? car_.length / 2 : 0.0;
        const double front = car_.reference == "centre" ? car_.length / 2 : car_.length;
        const double half = car_.width / 2;
        const double c = std::cos(s->getYaw()), sn = std::sin(s->getYaw());
        double px[4], py[4];
        const double us[4] = {-back, front, front, -back}, vs[4] = {-half, -half, half, half};
        double ymin = INFINITY, ymax = -INFINITY;
        for (int i = 0; i < 4; ++i) {
            px[i] = s->getX() + c * us[i] - sn * vs[i];
            py[i] = s->getY() + sn * us[i] + c * vs[i];
            if (px[i] < 0 || py[i] < 0 || px[i] > map_.width || py[i] > map_.height) return false;
            ymin = std::min(ymin, py[i]);
            ymax = std::max(ymax, py[i]);
        }
        const int row0 = std::max(0, static_cast<int>(std::floor(ymin)));
        const int row1 = std::min(static_cast<int>(std::ceil(ymax)) - 1, map_.height - 1);
        for (int row = row0; row <= row1; ++row) {
            const double y0 = row, y1 = row + 1.0;
            double lo = INFINITY, hi = -INFINITY;
            for (int i = 0; i < 4; ++i) {
                const double ax = px[i], ay = py[i], bx = px[(i + 1) % 4], by = py[(i + 1) % 4];
                const double ya = std::min(ay, by), yb = std::max(ay, by);
                if (yb < y0 || ya > y1) continue;
                if (ay == by) {
                    lo = std::min(lo, std::min(ax, bx));
                    hi = std::max(hi, std::max(ax, bx));
                    continue;
                }
                for (double y : {std::max(ya, y0), std::min(yb, y1)}) {
                    const double x = ax + (bx - ax) * (y - ay) / (by - ay);
                    lo = std::min(lo, x);
                    hi = std::max(hi, x);
                }
            }
            if (!(lo <= hi)) continue;
            const int c0 = std::max(0, static_cast<int>(std::floor(lo)));
            const int c1 = std::max(std::min(static_cast<int>(std::ceil(hi)), map_.width), c0 + 1);
            const size_t base = static_cast<size_t>(row) * (map_.width + 1);
            if (map_.row_prefix[base + c1] != map_.row_prefix[base + c0]) return false;
        }
        return true;
    }

private:
    const Map &map_;
    const Car &car_;
};

static void read_tasks(const char *path, Car &car, std::vector<Map> &maps, std::vector<Task> &tasks) {
    std::ifstream in(path);
    if (!in) fail(std::string("cannot open ") + path);
    std::string line, word;
    std::getline(in, line);
    if (line != "lodestar-car-tasks 1") fail("not a lodestar car task file");
    in >> word >> car.length >> car.width >> car.reference >> car.radius >> car.motion >> car.resolution;
    if (word != "car") fail("expected 'car LENGTH WIDTH REFERENCE RADIUS MOTION RESOLUTION'");
    size_t n = 0;
    in >> word >> n;
    if (word != "maps") fail("expected 'maps N'");
    maps.resize(n);
    for (auto &m : maps) {
        in >> word >> m.family >> m.width >> m.height;
        if (word != "map") fail("expected 'map FAMILY W H'");
        m.row_prefix.assign(static_cast<size_t>(m.width + 1) * m.height, 0);
        for (int y = 0; y < m.height; ++y) {
            in >> line;
            if (static_cast<int>(line.size()) != m.width) fail("a map row of the wrong width");
            const size_t base = static_cast<size_t>(y) * (m.width + 1);
            for (int x = 0; x < m.width; ++x) m.row_prefix[base + x + 1] = m.row_prefix[base + x] + (line[x] == '#');
        }
    }
    in >> word >> n;
    if (word != "tasks") fail("expected 'tasks N'");
    tasks.resize(n);
    for (auto &t : tasks) {
        in >> word >> t.map >> t.sx >> t.sy >> t.st >> t.gx >> t.gy >> t.gt;
        if (word != "task") fail("expected 'task MAP SX SY STHETA GX GY GTHETA'");
    }
}

int main(int argc, char **argv) {
    if (argc < 2) fail("usage: car_harness TASKS_FILE [RUNS] [BUDGET_SECONDS] [PLANNERS]");
    const int runs = argc > 2 ? std::atoi(argv[2]) : 3;
    const double budget = argc > 3 ? std::atof(argv[3]) : 1.0;
    std::vector<std::string> planners;
    {
        std::stringstream names(argc > 4 ? argv[4] : "rrtstar,informed,bitstar");
        std::string name;
        while (std::getline(names, name, ',')) planners.push_back(name);
    }
    ompl::msg::setLogLevel(ompl::msg::LOG_NONE);
    ompl::RNG::setSeed(99);
    Car car;
    std::vector<Map> maps;
    std::vector<Task> tasks;
    read_tasks(argv[1], car, maps, tasks);
    if (planners.size() == 1 && planners[0] == "motions") {
        // OMPL's discrete motion validator along the shortest Reeds–Shepp path, every 0.5 cells.
        const Map &m = maps[0];
        auto space = std::make_shared<ob::ReedsSheppStateSpace>(car.radius);
        ob::RealVectorBounds bounds(2);
        bounds.setLow(0, 0);
        bounds.setHigh(0, m.width);
        bounds.setLow(1, 0);
        bounds.setHigh(1, m.height);
        space->setBounds(bounds);
        auto si = std::make_shared<ob::SpaceInformation>(space);
        si->setStateValidityChecker(std::make_shared<FootprintChecker>(si, m, car));
        si->setStateValidityCheckingResolution(car.resolution / space->getMaximumExtent());
        si->setup();
        std::vector<ob::ScopedState<ob::SE2StateSpace>> from, to;
        for (const auto &t : tasks) {
            from.emplace_back(space);
            to.emplace_back(space);
            from.back()->setXY(t.sx, t.sy);
            from.back()->setYaw(t.st);
            to.back()->setXY(t.gx, t.gy);
            to.back()->setYaw(t.gt);
        }
        size_t accepted = 0, n = 0;
        for (size_t i = 0; i < tasks.size(); ++i) accepted += si->checkMotion(from[i].get(), to[i].get());
        const auto clock = std::chrono::steady_clock::now();
        for (int r = 0; r < runs; ++r)
            for (size_t i = 0; i < tasks.size(); ++i) n += si->checkMotion(from[i].get(), to[i].get());
        const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - clock).count();
        std::printf("OMPL DiscreteMotionValidator (exact pose test every 0.5 cells, not conservative): %.0f ns per motion, "
                    "%zu of %zu accepted (%zu)\n",
                    1e9 * s / (static_cast<double>(runs) * tasks.size()), accepted, tasks.size(), n);
        return 0;
    }
    std::printf("planner,family,task,run,solved,first_s,final_cost,seconds,history,iterations\n");
    for (size_t i = 0; i < tasks.size(); ++i) {
        const Task &t = tasks[i];
        const Map &m = maps[t.map];
        for (const auto &name : planners) {
            for (int r = 0; r < runs; ++r) {
                ob::StateSpacePtr space;
                if (car.motion == "dubins")
                    space = std::make_shared<ob::DubinsStateSpace>(car.radius);
                else
                    space = std::make_shared<ob::ReedsSheppStateSpace>(car.radius);
                ob::RealVectorBounds bounds(2);
                bounds.setLow(0, 0);
                bounds.setHigh(0, m.width);
                bounds.setLow(1, 0);
                bounds.setHigh(1, m.height);
                space->as<ob::SE2StateSpace>()->setBounds(bounds);
                auto si = std::make_shared<ob::SpaceInformation>(space);
                si->setStateValidityChecker(std::make_shared<FootprintChecker>(si, m, car));
                si->setStateValidityCheckingResolution(car.resolution / space->getMaximumExtent());
                si->setup();
                ob::ScopedState<ob::SE2StateSpace> start(space), goal(space);
                start->setXY(t.sx, t.sy);
                start->setYaw(t.st);
                goal->setXY(t.gx, t.gy);
                goal->setYaw(t.gt);
                auto pdef = std::make_shared<ob::ProblemDefinition>(si);
                pdef->setStartAndGoalStates(start, goal, 1e-6);
                pdef->setOptimizationObjective(std::make_shared<ob::PathLengthOptimizationObjective>(si));
                ob::PlannerPtr planner;
                if (name == "rrtstar")
                    planner = std::make_shared<og::RRTstar>(si);
                else if (name == "informed")
                    planner = std::make_shared<og::InformedRRTstar>(si);
                else if (name == "bitstar")
                    planner = std::make_shared<og::BITstar>(si);
                else
                    fail("unknown planner " + name);
                planner->setProblemDefinition(pdef);
                planner->setup();
                std::vector<std::pair<double, double>> history;
                auto clock = std::chrono::steady_clock::now();
                auto elapsed = [&] {
                    return std::chrono::duration<double>(std::chrono::steady_clock::now() - clock).count();
                };
                pdef->setIntermediateSolutionCallback(
                    [&](const ob::Planner *, const std::vector<const ob::State *> &, const ob::Cost cost) {
                        if (history.empty() || cost.value() < history.back().second - 1e-9)
                            history.emplace_back(elapsed(), cost.value());
                    });
                clock = std::chrono::steady_clock::now();
                const auto status = planner->solve(ob::timedPlannerTerminationCondition(budget));
                const double seconds = elapsed();
                const bool solved = status == ob::PlannerStatus::EXACT_SOLUTION;
                double final_cost = NAN;
                if (solved) {
                    final_cost = pdef->getSolutionPath()->cost(pdef->getOptimizationObjective()).value();
                    if (history.empty() || final_cost < history.back().second - 1e-9)
                        history.emplace_back(seconds, final_cost);
                } else {
                    history.clear();
                }
                std::string h;
                for (const auto &[s, c] : history) {
                    char buf[64];
                    std::snprintf(buf, sizeof buf, "%s%.6f:%.6f", h.empty() ? "" : ";", s, c);
                    h += buf;
                }
                std::printf("ompl_%s,%s,%zu,%d,%d,%s,%s,%.6f,%s,0\n", name.c_str(), m.family.c_str(), i, r, solved,
                            history.empty() ? "" : std::to_string(history.front().first).c_str(),
                            solved ? std::to_string(final_cost).c_str() : "", seconds, h.c_str());
                std::fflush(stdout);
            }
        }
    }
    return 0;
}
