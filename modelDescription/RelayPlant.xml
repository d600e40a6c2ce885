<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="3.0"
  modelName="RelayPlant"
  description="The analog part of the relay alone: y = F [v + alpha A_L u(t-L)], u = P u_d, z = v - u, with u_d an input held by the master"
  version="0.1.0"
  author="the sdrelay developers"
  license="MIT"
  copyright="Copyright (c) the sdrelay developers; MIT license"
  generationTool="sdrelay"
  instantiationToken="{5d7e1a00-0001-4c0d-9e11-7e1a75a71004}"
  variableNamingConvention="flat">

  <CoSimulation modelIdentifier="RelayPlant" canGetAndSetFMUState="true" canSerializeFMUState="true" canHandleVariableCommunicationStepSize="true" hasEventMode="true" mightReturnEarlyFromDoStep="true" providesDirectionalDerivatives="true" providesAdjointDerivatives="true"/>

  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="Hz"><BaseUnit s="-1"/></Unit>
  </UnitDefinitions>

  <TypeDefinitions>
    <Float64Type name="Time" quantity="Time" unit="s"/>
    <Float64Type name="Frequency" quantity="Frequency" unit="Hz"/>
  </TypeDefinitions>

  <LogCategories>
    <Category name="logEvents" description="sampling instants, delayed-hold switches and mode changes"/>
    <Category name="logStatusWarning" description="warnings"/>
    <Category name="logStatusError" description="errors: illegal calls, bad arguments, invalid parameters, divergence"/>
    <Category name="logStatusFatal" description="fatal errors"/>
    <Category name="logCalls" description="every FMI function call"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="200" stepSize="0.25"/>

  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" declaredType="Time" description="simulation time"/>

    <Float64 name="v_I" valueReference="1" causality="input" start="0" description="received baseband from the base station, in-phase"/>
    <Float64 name="v_Q" valueReference="2" causality="input" start="0" description="received baseband, quadrature"/>
    <Float64 name="ud_I" valueReference="3" causality="input" start="0" description="held canceller output u_d (connect Canceller.ud_I), in-phase; held constant over each communication step"/>
    <Float64 name="ud_Q" valueReference="4" causality="input" start="0" description="held canceller output u_d, quadrature"/>

    <Float64 name="u_I" valueReference="10" causality="output" description="relay output u = P u_d, in-phase"/>
    <Float64 name="u_Q" valueReference="11" causality="output" description="relay output, quadrature"/>
    <Float64 name="y_I" valueReference="12" causality="output" description="antenna signal after F, y = F [v + alpha A_L u(t-L)], in-phase"/>
    <Float64 name="y_Q" valueReference="13" causality="output" description="antenna signal after F, quadrature"/>
    <Float64 name="z_I" valueReference="14" causality="output" description="error z = v - u, in-phase"/>
    <Float64 name="z_Q" valueReference="15" causality="output" description="error z = v - u, quadrature"/>

    <Float64 name="a1" valueReference="101" causality="parameter" variability="fixed" start="1" description="low-noise amplifier gain; finite, &gt;= 0"/>
    <Float64 name="a2" valueReference="102" causality="parameter" variability="fixed" start="2000" description="power amplifier gain; finite, &gt;= 0"/>
    <Float64 name="r" valueReference="103" causality="parameter" variability="fixed" start="0.15" description="attenuation of the coupling channel; finite, &gt;= 0 (alpha = a1 a2 r must be finite)"/>
    <Float64 name="L" valueReference="104" causality="parameter" variability="fixed" start="1" declaredType="Time" description="loop-back delay; finite, 0 &lt;= L &lt;= 1e6 (any value: the plant delays its input exactly)"/>
    <Float64 name="f" valueReference="105" causality="parameter" variability="fixed" start="10000" declaredType="Frequency" description="carrier frequency (enters through A_L = rotation by 2 pi f L); finite"/>
    <Float64 name="T_P" valueReference="106" causality="parameter" variability="fixed" start="0.001" declaredType="Time" description="time constant of the post filter P(s) = 1/(T_P s + 1) on I and Q; finite, &gt; 0"/>
    <Float64 name="T_F" valueReference="107" causality="parameter" variability="fixed" start="0" declaredType="Time" description="time constant of the anti-alias filter F(s) = 1/(T_F s + 1); 0 gives F = I; finite, &gt;= 0"/>
    <Float64 name="channel_gain_scale" valueReference="113" causality="parameter" variability="tunable" start="1" description="drift of the true loop-back channel: factor on a2; finite, 0 &lt;= x &lt;= 1e6. A value set at a communication point acts from that point on (with communication steps h, at the sampling instants: the rule of RelayStation and the library)"/>
    <Float64 name="channel_phase_deg" valueReference="114" causality="parameter" variability="tunable" start="0" description="drift of the true loop-back channel: carrier phase offset in degrees added to 2 pi f L; finite, |x| &lt;= 1e9; acts from the communication point it is set at"/>
    <Float64 name="path2_r" valueReference="131" causality="parameter" variability="tunable" start="0" description="true loop-back channel, extra path 2 (a reflection): attenuation r_2; its loop gain is a1 a2 channel_gain_scale r_2 (the same amplifiers as the main path); 0 (the default) is the paper's single path; finite, 0 &lt;= x &lt;= 1e6. Acts from the communication point it is set at, as channel_gain_scale; the cancellers keep their nominal single-path design"/>
    <Float64 name="path2_L" valueReference="132" causality="parameter" variability="fixed" start="2" declaredType="Time" description="true loop-back channel, extra path 2: delay L_2; finite, 0 &lt;= x &lt;= 1e6 (any value: the plant delays its input exactly); a delay equal to another path's shares that path's delayed copy of P"/>
    <Float64 name="path2_phase_deg" valueReference="133" causality="parameter" variability="tunable" start="0" description="true loop-back channel, extra path 2: carrier phase offset in degrees, the path's phase being 2 pi f L_2 + this (+ channel_phase_deg, which turns every path); finite, |x| &lt;= 1e9; tunable as path2_r"/>
    <Float64 name="path3_r" valueReference="134" causality="parameter" variability="tunable" start="0" description="true loop-back channel, extra path 3 (a reflection): attenuation r_3; its loop gain is a1 a2 channel_gain_scale r_3 (the same amplifiers as the main path); 0 (the default) is the paper's single path; finite, 0 &lt;= x &lt;= 1e6. Acts from the communication point it is set at, as channel_gain_scale; the cancellers keep their nominal single-path design"/>
    <Float64 name="path3_L" valueReference="135" causality="parameter" variability="fixed" start="3" declaredType="Time" description="true loop-back channel, extra path 3: delay L_3; finite, 0 &lt;= x &lt;= 1e6 (any value: the plant delays its input exactly); a delay equal to another path's shares that path's delayed copy of P"/>
    <Float64 name="path3_phase_deg" valueReference="136" causality="parameter" variability="tunable" start="0" description="true loop-back channel, extra path 3: carrier phase offset in degrees, the path's phase being 2 pi f L_3 + this (+ channel_phase_deg, which turns every path); finite, |x| &lt;= 1e9; tunable as path3_r"/>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="10" dependencies=""/>
    <Output valueReference="11" dependencies=""/>
    <Output valueReference="12" dependencies="1" dependenciesKind="fixed"/>
    <Output valueReference="13" dependencies="2" dependenciesKind="fixed"/>
    <Output valueReference="14" dependencies="1" dependenciesKind="constant"/>
    <Output valueReference="15" dependencies="2" dependenciesKind="constant"/>
    <InitialUnknown valueReference="10"/>
    <InitialUnknown valueReference="11"/>
    <InitialUnknown valueReference="12"/>
    <InitialUnknown valueReference="13"/>
    <InitialUnknown valueReference="14"/>
    <InitialUnknown valueReference="15"/>
  </ModelStructure>
</fmiModelDescription>
