// The OMPL half of the comparison (benches/ompl/run.sh): OMPL's RRT* and Informed RRT* on the
// tasks lodestar wrote (`planning_tasks write`), with a native grid validity checker.
//
// usage: harness TASKS_FILE [RUNS] [BUDGET_SECONDS]
//
// Prints the same CSV columns as lodestar's `planning_tasks run`. Settings are OMPL's defaults:
// range = 0.2 x the space's maximum extent (the diagonal), goal bias 0.05, the default rewiring
// rule; the state space is [0, W] x [0, H]; a state is valid when its cell is free; motions are
// checked every 0.5 cells (OMPL's discrete motion validator). Each run stops at 1.01 c* (the
// objective's cost threshold) or the budget; every improvement is timed by the intermediate-
// solution callback.

#include <ompl/base/ProblemDefinition.h>
#include <ompl/base/SpaceInformation.h>
#include <ompl/base/goals/GoalState.h>
#include <ompl/base/objectives/PathLengthOptimizationObjective.h>
#include <ompl/base/spaces/RealVectorStateSpace.h>
#include <ompl/geometric/planners/rrt/InformedRRTstar.h>
#include <ompl/geometric/planners/rrt/RRTstar.h>
#include <ompl/util/Console.h>
#include <ompl/util/RandomNumbers.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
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
    std::vector<unsigned char> obstacle;  // row-major, y = 0 first
};

struct Task {
    int map = 0;
    double sx, sy, gx, gy, optimum;
};

class GridChecker : public ob::StateValidityChecker {
public:
    GridChecker(const ob::SpaceInformationPtr &si, const Map &map) : ob::StateValidityChecker(si), map_(map) {}
    bool isValid(const ob::State *state) const override {
        const double *v = state->as<ob::RealVectorStateSpace::StateType>()->values;
        const int x = static_cast<int>(std::floor(v[0])), y = static_cast<int>(std::floor(v[1]));
        if (x < 0 || y < 0 || x >= map_.width || y >= map_.height) return false;
        return map_.obstacle[static_cast<size_t>(y) * map_.width + x] == 0;
    }

private:
    const Map &map_;
};

static void fail(const std::string &why) {
    std::cerr << "harness: " << why << "\n";
    std::exit(2);
}

static void read_tasks(const char *path, std::vector<Map> &maps, std::vector<Task> &tasks) {
    std::ifstream in(path);
    if (!in) fail(std::string("cannot open ") + path);
    std::string line, word;
    std::getline(in, line);
    if (line != "lodestar-tasks 1") fail("not a lodestar task file");
    size_t n = 0;
    in >> word >> n;
    if (word != "maps") fail("expected 'maps N'");
    maps.resize(n);
    for (auto &m : maps) {
        in >> word >> m.family >> m.width >> m.height;
        if (word != "map") fail("expected 'map FAMILY W H'");
        m.obstacle.resize(static_cast<size_t>(m.width) * m.height);
        for (int y = 0; y < m.height; ++y) {
            in >> line;
            if (static_cast<int>(line.size()) != m.width) fail("a map row of the wrong width");
            for (int x = 0; x < m.width; ++x) m.obstacle[static_cast<size_t>(y) * m.width + x] = line[x] == '#';
        }
    }
    in >> word >> n;
    if (word != "tasks") fail("expected 'tasks N'");
    tasks.resize(n);
    for (auto &t : tasks) {
        in >> word >> t.map >> t.sx >> t.sy >> t.gx >> t.gy >> t.optimum;
        if (word != "task") fail("expected 'task MAP SX SY GX GY CSTAR'");
    }
}

// RRT*'s tree size (its nearest-neighbour structure holds every motion) without building
// PlannerData, which copies the whole tree.
template <class Planner>
struct Counted : Planner {
    using Planner::Planner;
    unsigned motions() const { return this->nn_ ? static_cast<unsigned>(this->nn_->size()) : 0; }
};

struct Reach {
    double seconds = -1;
    unsigned nodes = 0;
};

int main(int argc, char **argv) {
    if (argc < 2) fail("usage: harness TASKS_FILE [RUNS] [BUDGET_SECONDS]");
    const int runs = argc > 2 ? std::atoi(argv[2]) : 5;
    const double budget = argc > 3 ? std::atof(argv[3]) : 1.0;
    ompl::msg::setLogLevel(ompl::msg::LOG_NONE);
    ompl::RNG::setSeed(99);
    std::vector<Map> maps;
    std::vector<Task> tasks;
    read_tasks(argv[1], maps, tasks);
    std::printf("planner,family,task,run,first_s,t105_s,t101_s,final_ratio,iterations,nodes,nodes105,nodes101\n");
    for (size_t i = 0; i < tasks.size(); ++i) {
        const Task &t = tasks[i];
        const Map &m = maps[t.map];
        for (int informed = 0; informed < 2; ++informed) {
            for (int r = 0; r < runs; ++r) {
                auto space = std::make_shared<ob::RealVectorStateSpace>(2);
                ob::RealVectorBounds bounds(2);
                bounds.setLow(0, 0);
                bounds.setHigh(0, m.width);
                bounds.setLow(1, 0);
                bounds.setHigh(1, m.height);
                space->setBounds(bounds);
                auto si = std::make_shared<ob::SpaceInformation>(space);
                si->setStateValidityChecker(std::make_shared<GridChecker>(si, m));
                si->setStateValidityCheckingResolution(0.5 / space->getMaximumExtent());
                si->setup();
                ob::ScopedState<> start(space), goal(space);
                start[0] = t.sx;
                start[1] = t.sy;
                goal[0] = t.gx;
                goal[1] = t.gy;
                auto pdef = std::make_shared<ob::ProblemDefinition>(si);
                pdef->setStartAndGoalStates(start, goal, 1e-6);
                auto objective = std::make_shared<ob::PathLengthOptimizationObjective>(si);
                objective->setCostThreshold(ob::Cost(1.01 * t.optimum + 1e-9));
                pdef->setOptimizationObjective(objective);
                std::shared_ptr<og::RRTstar> planner;
                std::function<unsigned()> motions;
                if (informed) {
                    auto p = std::make_shared<Counted<og::InformedRRTstar>>(si);
                    motions = [p] { return p->motions(); };
                    planner = p;
                } else {
                    auto p = std::make_shared<Counted<og::RRTstar>>(si);
                    motions = [p] { return p->motions(); };
                    planner = p;
                }
                planner->setProblemDefinition(pdef);
                planner->setup();
                Reach first, r105, r101;
                double best = INFINITY;
                auto clock = std::chrono::steady_clock::now();
                auto elapsed = [&] {
                    return std::chrono::duration<double>(std::chrono::steady_clock::now() - clock).count();
                };
                pdef->setIntermediateSolutionCallback(
                    [&](const ob::Planner *, const std::vector<const ob::State *> &, const ob::Cost cost) {
                        const double s = elapsed();
                        const unsigned nodes = motions();
                        best = std::min(best, cost.value());
                        if (first.seconds < 0) first = {s, nodes};
                        if (r105.seconds < 0 && cost.value() <= 1.05 * t.optimum + 1e-9) r105 = {s, nodes};
                        if (r101.seconds < 0 && cost.value() <= 1.01 * t.optimum + 1e-9) r101 = {s, nodes};
                    });
                clock = std::chrono::steady_clock::now();
                planner->solve(ob::timedPlannerTerminationCondition(budget));
                const unsigned iterations = planner->numIterations();
                const unsigned nodes = motions();
                auto cell = [](double v) { return v < 0 ? std::string() : std::to_string(v); };
                auto count = [](const Reach &x) { return x.seconds < 0 ? std::string() : std::to_string(x.nodes); };
                std::printf("%s,%s,%zu,%d,%s,%s,%s,%s,%u,%u,%s,%s\n", informed ? "ompl_informed" : "ompl_rrtstar",
                            m.family.c_str(), i, r, cell(first.seconds).c_str(), cell(r105.seconds).c_str(),
                            cell(r101.seconds).c_str(),
                            std::isfinite(best) ? std::to_string(best / t.optimum).c_str() : "", iterations, nodes,
                            count(r105).c_str(), count(r101).c_str());
            }
        }
    }
    return 0;
}
