# Both p_ff blocks on the nominal muscle and on one 50 % slower: 2 controllers x 1 scenario x 2 cases.
campaign:
  name: first_order_muscle
  description: pam-demo-ext's law on its rig, nominal and with a slower muscle.
  rigs:
    first_order_muscle:
      file: first_order_muscle.yaml
      controllers: [p_ff, p_ff_soft]
      scenarios: [sinusoid]
      duration_s: 5.0
  cases:
    nominal:
      description: the rig file as it is
    slow_muscle:
      description: muscle time constant +50 %
      perturb:
        plant.params.time_constant_s: {mode: relative, values: [0.5]}
