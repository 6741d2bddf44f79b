"""The embeddable controller: global path, MPC, safety filter and recoveries, called once per
tick (`Controller.step`), and the arm schedule it is told of."""
