# pyvisa-sim definition of an AimTTi CPX400DP (outputs 1 and 2), for smoke tests of the
# driver's command set and framing.  No physics: readbacks are fixed; the virtual
# CPX400DP (sim_plant/virtual/cpx400dp_server.py) is the one with CV/CC and trips.
# Use: pyvisa.ResourceManager("<path>/cpx400dp_sim.yaml@sim")
spec: "1.1"
devices:
  cpx400dp:
    eom:
      ASRL INSTR:
        q: "\n"
        r: "\r\n"
      TCPIP SOCKET:
        q: "\n"
        r: "\r\n"
    error: ERROR
    dialogues:
      - q: "*IDN?"
        r: "THURLBY THANDAR, CPX400DP, 0, 1.00-4.00"
      - q: "IFLOCK"
        r: "1"
      - q: "IFLOCK?"
        r: "1"
      - q: "IFUNLOCK"
        r: "0"
      - q: "*CLS"
      - q: "*RST"
      - q: "CONFIG 2"
      - q: "TRIPRST"
      - q: "LOCAL"
      - q: "EER?"
        r: "0"
      - q: "QER?"
        r: "0"
      - q: "*ESR?"
        r: "0"
      - q: "*STB?"
        r: "0"
      - q: "*OPC?"
        r: "1"
      - q: "*TST?"
        r: "0"
      - q: "*ESE?"
        r: "0"
      - q: "*SRE?"
        r: "0"
      - q: "OPALL 0"
      - q: "LSR1?"
        r: "2"
      - q: "V1O?"
        r: "1.000V"
      - q: "I1O?"
        r: "0.500A"
      - q: "LSR2?"
        r: "2"
      - q: "V2O?"
        r: "2.000V"
      - q: "I2O?"
        r: "0.250A"
    properties:
      voltage:
        default: 0.0
        getter:
          q: "V1?"
          r: "V1 {:.3f}"
        setter:
          q: "V1 {:.3f}"
        specs:
          min: 0
          max: 60
          type: float
      current:
        default: 0.0
        getter:
          q: "I1?"
          r: "I1 {:.3f}"
        setter:
          q: "I1 {:.3f}"
        specs:
          min: 0
          max: 20
          type: float
      ovp:
        default: 66.0
        getter:
          q: "OVP1?"
          r: "VP1 {:.3f}"
        setter:
          q: "OVP1 {:.3f}"
        specs:
          min: 1
          max: 66
          type: float
      ocp:
        default: 22.0
        getter:
          q: "OCP1?"
          r: "CP1 {:.3f}"
        setter:
          q: "OCP1 {:.3f}"
        specs:
          min: 0.1
          max: 22
          type: float
      output:
        default: 0
        getter:
          q: "OP1?"
          r: "{:d}"
        setter:
          q: "OP1 {:d}"
        specs:
          valid: [0, 1]
          type: int

      voltage2:
        default: 0.0
        getter:
          q: "V2?"
          r: "V2 {:.3f}"
        setter:
          q: "V2 {:.3f}"
        specs:
          min: 0
          max: 60
          type: float
      current2:
        default: 0.0
        getter:
          q: "I2?"
          r: "I2 {:.3f}"
        setter:
          q: "I2 {:.3f}"
        specs:
          min: 0
          max: 20
          type: float
      ovp2:
        default: 66.0
        getter:
          q: "OVP2?"
          r: "VP2 {:.3f}"
        setter:
          q: "OVP2 {:.3f}"
        specs:
          min: 1
          max: 66
          type: float
      ocp2:
        default: 22.0
        getter:
          q: "OCP2?"
          r: "CP2 {:.3f}"
        setter:
          q: "OCP2 {:.3f}"
        specs:
          min: 0.1
          max: 22
          type: float
      output2:
        default: 0
        getter:
          q: "OP2?"
          r: "{:d}"
        setter:
          q: "OP2 {:d}"
        specs:
          valid: [0, 1]
          type: int

resources:
  TCPIP0::127.0.0.1::9221::SOCKET:
    device: cpx400dp
  ASRL1::INSTR:
    device: cpx400dp
