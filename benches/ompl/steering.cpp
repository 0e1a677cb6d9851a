// OMPL 1.5's Dubins and Reeds–Shepp lengths for pose pairs, the reference lodestar's steering is
// tested against (crates/planner/tests/data/ompl_steering.csv; made by benches/ompl/steering.sh).
//
// stdin: lines "x1 y1 yaw1 x2 y2 yaw2 radius"; stdout: CSV with OMPL's two lengths appended.
#include <ompl/base/spaces/DubinsStateSpace.h>
#include <ompl/base/spaces/ReedsSheppStateSpace.h>
#include <cstdio>

namespace ob = ompl::base;

int main() {
    double x1, y1, t1, x2, y2, t2, r;
    std::printf("x1,y1,theta1,x2,y2,theta2,radius,dubins,reeds_shepp\n");
    while (std::scanf("%lf %lf %lf %lf %lf %lf %lf", &x1, &y1, &t1, &x2, &y2, &t2, &r) == 7) {
        ob::DubinsStateSpace dubins(r);
        ob::ReedsSheppStateSpace rs(r);
        ob::State *a = dubins.allocState(), *b = dubins.allocState();
        auto set = [](ob::State *s, double x, double y, double t) {
            auto *se2 = s->as<ob::SE2StateSpace::StateType>();
            se2->setXY(x, y);
            se2->setYaw(t);
        };
        set(a, x1, y1, t1);
        set(b, x2, y2, t2);
        std::printf("%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g\n", x1, y1, t1, x2, y2, t2, r,
                    dubins.distance(a, b), rs.distance(a, b));
        dubins.freeState(a);
        dubins.freeState(b);
    }
}
