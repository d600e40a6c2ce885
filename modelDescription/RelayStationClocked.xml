<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="3.0"
  modelName="RelayStationClocked"
  description="Full-duplex amplify-and-forward relay: analog loop (anti-alias filter F, post filter P, loop-back alpha A_L u(t-L)) closed by the sampled-data H-infinity canceller K(z); the sampling is the periodic input Clock `sample` (interval h), y_s and u_d are its clocked variables; `ud` at a sampling instant t0 + n h is the new value u_d[n], computed from the inputs set at that instant and held until the next sample (the hold's right-continuous convention, the same in RelayStation, RelayStationClocked and Canceller) (here: the tick of `sample`; outside an active clock the clocked variables read as their values of the last tick)"
  version="0.1.0"
  author="the sdrelay developers"
  license="MIT"
  copyright="Copyright (c) the sdrelay developers; MIT license"
  generationTool="sdrelay"
  instantiationToken="{5d7e1a00-0001-4c0d-9e11-7e1a75a71002}"
  variableNamingConvention="flat">

  <ModelExchange modelIdentifier="RelayStationClocked" canGetAndSetFMUState="true" canSerializeFMUState="true" needsCompletedIntegratorStep="false" providesDirectionalDerivatives="true" providesAdjointDerivatives="true"/>

  <CoSimulation modelIdentifier="RelayStationClocked" canGetAndSetFMUState="true" canSerializeFMUState="true" canHandleVariableCommunicationStepSize="true" hasEventMode="true" mightReturnEarlyFromDoStep="true" providesDirectionalDerivatives="true" providesAdjointDerivatives="true"/>

  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="Hz"><BaseUnit s="-1"/></Unit>
  </UnitDefinitions>

  <TypeDefinitions>
    <Float64Type name="Time" quantity="Time" unit="s"/>
    <Float64Type name="Frequency" quantity="Frequency" unit="Hz"/>
    <EnumerationType name="Pulse">
      <Item name="square" value="1" description="square pulse, design weight W(s) = 1/(2s+1)"/>
      <Item name="rrc" value="2" description="root-raised-cosine pulse, design weight W(s) = 1/(2s+1)^4"/>
    </EnumerationType>
    <EnumerationType name="CancellerKind">
      <Item name="hinf" value="1" description="the sampled-data H-infinity canceller synthesised by the design core (FSFH, N, eps), verified gamma"/>
      <Item name="ideal" value="2" description="the ideal internal-model canceller Q = I: cancels the sampled loop-back exactly, u_d[n] = (F v)(n h); gamma not computed (NaN)"/>
      <Item name="adaptive" value="3" description="the library's adaptive canceller (sdrelay::adaptive): the designed Q with the internal model estimated online by whitened RLS (4 complex taps; whitener fitted during a start-up at -100 dB relay gain over 1e4 h, gain ramp over 2e4 h, guard), starting from the nominal single path; gamma is the designed Q's"/>
      <Item name="robust" value="4" description="the robust fixed canceller (sdrelay::robust, --robust D): stable for every relative loop-back channel error of modulus up to robust_margin; gamma is its verified bound"/>
    </EnumerationType>
    <EnumerationType name="DesignMethod">
      <Item name="fsfh" value="1" description="the paper's design: FSFH lifting with N fast steps a period, discrete H-infinity synthesis on the lifted plant (sdrelay design --method fsfh)"/>
      <Item name="exact" value="2" description="the optimal sampled-data canceller without lifting approximation: gamma iteration on the exact gamma-equivalent discrete plant, every level verified by the exact sampled-data norm (sdrelay design --method exact; N then only sets the grid of the loop-back delay)"/>
    </EnumerationType>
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
    <Float64 name="v_Q" valueReference="2" causality="input" start="0" description="received baseband from the base station, quadrature"/>

    <Float64 name="u_I" valueReference="10" causality="output" description="relay output u = P H u_d, in-phase"/>
    <Float64 name="u_Q" valueReference="11" causality="output" description="relay output u = P H u_d, quadrature"/>
    <Float64 name="y_I" valueReference="12" causality="output" description="antenna signal after F, y = F [v + alpha A_L u(t-L)], in-phase"/>
    <Float64 name="y_Q" valueReference="13" causality="output" description="antenna signal after F, quadrature"/>
    <Float64 name="z_I" valueReference="14" causality="output" description="error z = v - u, in-phase"/>
    <Float64 name="z_Q" valueReference="15" causality="output" description="error z = v - u, quadrature"/>
    <Float64 name="ud_I" valueReference="16" causality="output" variability="discrete" clocks="200" description="canceller output u_d[n]: at the tick of `sample` the new value, computed from the v set at the tick; held by the zero-order hold until the next tick (read outside an active clock: the value of the last tick), in-phase"/>
    <Float64 name="ud_Q" valueReference="17" causality="output" variability="discrete" clocks="200" description="canceller output u_d[n], quadrature"/>

    <Clock name="sample" valueReference="200" causality="input" variability="discrete" intervalVariability="constant" intervalDecimal="1" description="the sampler and hold: periodic input Clock with interval h, first tick at the start time"/>
    <Float64 name="ys_I" valueReference="201" causality="output" variability="discrete" clocks="200" description="sampled antenna signal y_d[n] = y(n h): at the tick the sample being taken, afterwards the last sample, in-phase"/>
    <Float64 name="ys_Q" valueReference="202" causality="output" variability="discrete" clocks="200" description="sampled antenna signal y_d[n], quadrature"/>
    <Float64 name="chat_re_1" valueReference="40" causality="output" variability="discrete" description="canceller = adaptive: real part of the estimated loop-back tap at lag chat_first_lag + 0 (y_d = v_d + sum_k c_k u_d[n - k]), after the last sample; 0 for the other cancellers"/>
    <Float64 name="chat_im_1" valueReference="44" causality="output" variability="discrete" description="imaginary part of the estimated tap at lag chat_first_lag + 0"/>
    <Float64 name="chat_re_2" valueReference="41" causality="output" variability="discrete" description="canceller = adaptive: real part of the estimated loop-back tap at lag chat_first_lag + 1 (y_d = v_d + sum_k c_k u_d[n - k]), after the last sample; 0 for the other cancellers"/>
    <Float64 name="chat_im_2" valueReference="45" causality="output" variability="discrete" description="imaginary part of the estimated tap at lag chat_first_lag + 1"/>
    <Float64 name="chat_re_3" valueReference="42" causality="output" variability="discrete" description="canceller = adaptive: real part of the estimated loop-back tap at lag chat_first_lag + 2 (y_d = v_d + sum_k c_k u_d[n - k]), after the last sample; 0 for the other cancellers"/>
    <Float64 name="chat_im_3" valueReference="46" causality="output" variability="discrete" description="imaginary part of the estimated tap at lag chat_first_lag + 2"/>
    <Float64 name="chat_re_4" valueReference="43" causality="output" variability="discrete" description="canceller = adaptive: real part of the estimated loop-back tap at lag chat_first_lag + 3 (y_d = v_d + sum_k c_k u_d[n - k]), after the last sample; 0 for the other cancellers"/>
    <Float64 name="chat_im_4" valueReference="47" causality="output" variability="discrete" description="imaginary part of the estimated tap at lag chat_first_lag + 3"/>
    <Float64 name="canceller_gain" valueReference="48" causality="output" variability="discrete" description="canceller = adaptive: the relay gain g of the start-up ramp and the guard (1 at full gain), after the last sample; 1 for the other cancellers"/>
    <Float64 name="guard_events" valueReference="49" causality="output" variability="discrete" description="canceller = adaptive: how often the guard backed the gain off so far; 0 for the other cancellers"/>

    <Float64 name="x_F_I" valueReference="20" causality="local" variability="continuous" initial="exact" start="0" reinit="true" description="state of the anti-alias filter F, in-phase (constant 0 when T_F = 0)"/>
    <Float64 name="x_F_Q" valueReference="21" causality="local" variability="continuous" initial="exact" start="0" reinit="true" description="state of F, quadrature"/>
    <Float64 name="x_P_I" valueReference="22" causality="local" variability="continuous" initial="exact" start="0" reinit="true" description="state of the post filter P, in-phase"/>
    <Float64 name="x_P_Q" valueReference="23" causality="local" variability="continuous" initial="exact" start="0" reinit="true" description="state of P, quadrature"/>
    <Float64 name="x_Pd_I" valueReference="24" causality="local" variability="continuous" initial="exact" start="0" reinit="true" description="state of the copy of P driven by u_d(t-L) (produces u(t-L)), in-phase"/>
    <Float64 name="x_Pd_Q" valueReference="25" causality="local" variability="continuous" initial="exact" start="0" reinit="true" description="state of the delayed copy of P, quadrature"/>
    <Float64 name="x_Pd2_I" valueReference="140" causality="local" variability="continuous" initial="exact" start="0" reinit="true" description="state of the copy of P driven by u_d(t-L_2) (produces u(t-L_2) for the extra path 2), in-phase (constant when L_2 equals L: that path then uses x_Pd)"/>
    <Float64 name="x_Pd2_Q" valueReference="141" causality="local" variability="continuous" initial="exact" start="0" reinit="true" description="state of the copy of P for path 2, quadrature"/>
    <Float64 name="x_Pd3_I" valueReference="142" causality="local" variability="continuous" initial="exact" start="0" reinit="true" description="state of the copy of P driven by u_d(t-L_3) (extra path 3), in-phase (constant when L_3 equals L or L_2)"/>
    <Float64 name="x_Pd3_Q" valueReference="143" causality="local" variability="continuous" initial="exact" start="0" reinit="true" description="state of the copy of P for path 3, quadrature"/>
    <Float64 name="der(x_F_I)" valueReference="30" causality="local" variability="continuous" derivative="20"/>
    <Float64 name="der(x_F_Q)" valueReference="31" causality="local" variability="continuous" derivative="21"/>
    <Float64 name="der(x_P_I)" valueReference="32" causality="local" variability="continuous" derivative="22"/>
    <Float64 name="der(x_P_Q)" valueReference="33" causality="local" variability="continuous" derivative="23"/>
    <Float64 name="der(x_Pd_I)" valueReference="34" causality="local" variability="continuous" derivative="24"/>
    <Float64 name="der(x_Pd_Q)" valueReference="35" causality="local" variability="continuous" derivative="25"/>
    <Float64 name="der(x_Pd2_I)" valueReference="150" causality="local" variability="continuous" derivative="140"/>
    <Float64 name="der(x_Pd2_Q)" valueReference="151" causality="local" variability="continuous" derivative="141"/>
    <Float64 name="der(x_Pd3_I)" valueReference="152" causality="local" variability="continuous" derivative="142"/>
    <Float64 name="der(x_Pd3_Q)" valueReference="153" causality="local" variability="continuous" derivative="143"/>

    <Float64 name="h" valueReference="100" causality="local" variability="constant" start="1" declaredType="Time" description="sampling period: the interval of the Clock `sample` (constant; to change it, change intervalDecimal and this start value together)"/>
    <Float64 name="a1" valueReference="101" causality="parameter" variability="fixed" start="1" description="low-noise amplifier gain; finite, &gt;= 0"/>
    <Float64 name="a2" valueReference="102" causality="parameter" variability="fixed" start="2000" description="power amplifier gain; finite, &gt;= 0"/>
    <Float64 name="r" valueReference="103" causality="parameter" variability="fixed" start="0.15" description="attenuation of the coupling channel; finite, &gt;= 0 (alpha = a1 a2 r must be finite)"/>
    <Float64 name="L" valueReference="104" causality="parameter" variability="fixed" start="1" declaredType="Time" description="loop-back delay; a whole multiple of h/N, 0 &lt;= L &lt;= 64 h"/>
    <Float64 name="f" valueReference="105" causality="parameter" variability="fixed" start="10000" declaredType="Frequency" description="carrier frequency (enters through A_L = rotation by 2 pi f L); finite"/>
    <Float64 name="T_P" valueReference="106" causality="parameter" variability="fixed" start="0.001" declaredType="Time" description="time constant of the post filter P(s) = 1/(T_P s + 1) on I and Q; finite, &gt; 0"/>
    <Float64 name="T_F" valueReference="107" causality="parameter" variability="fixed" start="0" declaredType="Time" description="time constant of the anti-alias filter F(s) = 1/(T_F s + 1); 0 gives F = I; finite, &gt;= 0"/>
    <Enumeration name="W" valueReference="108" declaredType="Pulse" causality="parameter" variability="fixed" start="1" description="design weight preset (the set of inputs v = W w the canceller is designed for)"/>
    <Int32 name="N" valueReference="109" causality="parameter" variability="fixed" start="16" min="1" max="4096" description="fast-sample fast-hold lifting factor of the design; 1 &lt;= N &lt;= 4096"/>
    <Float64 name="eps" valueReference="110" causality="parameter" variability="fixed" start="0.0001" description="measurement-noise regularisation of the singular design problem; 0 &lt; eps &lt;= 1"/>
    <Enumeration name="canceller" valueReference="111" declaredType="CancellerKind" causality="parameter" variability="fixed" start="1" description="which canceller to run: 1 = hinf (designed), 2 = ideal (Q = I), 3 = adaptive, 4 = robust; every one is designed for the nominal channel (a2, r, L, f)"/>
    <Float64 name="robust_margin" valueReference="112" causality="parameter" variability="fixed" start="0.1" description="canceller = robust: the relative loop-back channel error (complex, gain and phase together) the design keeps stable; 0 &lt; robust_margin &lt; 1"/>
    <Float64 name="channel_gain_scale" valueReference="113" causality="parameter" variability="tunable" start="1" description="drift of the true loop-back channel: factor on a2 (the amplifier gain every path goes through); finite, 0 &lt;= x &lt;= 1e6. A value set before a tick of `sample` acts from that tick on (piecewise constant per period, the library's rule); the cancellers keep their nominal design"/>
    <Float64 name="channel_phase_deg" valueReference="114" causality="parameter" variability="tunable" start="0" description="drift of the true loop-back channel: carrier phase offset in degrees added to 2 pi f L; finite, |x| &lt;= 1e9. Takes effect at the next tick, as channel_gain_scale"/>
    <Float64 name="path2_r" valueReference="131" causality="parameter" variability="tunable" start="0" description="true loop-back channel, extra path 2 (a reflection): attenuation r_2; its loop gain is a1 a2 channel_gain_scale r_2 (the same amplifiers as the main path); 0 (the default) is the paper's single path; finite, 0 &lt;= x &lt;= 1e6. A value set before a tick of `sample` acts from that tick on, as channel_gain_scale; the cancellers keep their nominal single-path design"/>
    <Float64 name="path2_L" valueReference="132" causality="parameter" variability="fixed" start="2" declaredType="Time" description="true loop-back channel, extra path 2: delay L_2; a whole multiple of h/N, 0 &lt;= L &lt;= 64 h; a delay equal to another path's shares that path's delayed copy of P"/>
    <Float64 name="path2_phase_deg" valueReference="133" causality="parameter" variability="tunable" start="0" description="true loop-back channel, extra path 2: carrier phase offset in degrees, the path's phase being 2 pi f L_2 + this (+ channel_phase_deg, which turns every path); finite, |x| &lt;= 1e9; tunable as path2_r"/>
    <Float64 name="path3_r" valueReference="134" causality="parameter" variability="tunable" start="0" description="true loop-back channel, extra path 3 (a reflection): attenuation r_3; its loop gain is a1 a2 channel_gain_scale r_3 (the same amplifiers as the main path); 0 (the default) is the paper's single path; finite, 0 &lt;= x &lt;= 1e6. A value set before a tick of `sample` acts from that tick on, as channel_gain_scale; the cancellers keep their nominal single-path design"/>
    <Float64 name="path3_L" valueReference="135" causality="parameter" variability="fixed" start="3" declaredType="Time" description="true loop-back channel, extra path 3: delay L_3; a whole multiple of h/N, 0 &lt;= L &lt;= 64 h; a delay equal to another path's shares that path's delayed copy of P"/>
    <Float64 name="path3_phase_deg" valueReference="136" causality="parameter" variability="tunable" start="0" description="true loop-back channel, extra path 3: carrier phase offset in degrees, the path's phase being 2 pi f L_3 + this (+ channel_phase_deg, which turns every path); finite, |x| &lt;= 1e9; tunable as path3_r"/>
    <Enumeration name="method" valueReference="130" declaredType="DesignMethod" causality="parameter" variability="fixed" start="1" description="how the canceller's Q is synthesised (canceller = hinf, adaptive): 1 = fsfh (the paper's FSFH lifting at N), 2 = exact (the optimal sampled-data canceller, no lifting approximation); the choice of sdrelay design --method. exact is refused with canceller = robust (an FSFH design); ignored by canceller = ideal"/>

    <Float64 name="gamma" valueReference="120" causality="calculatedParameter" variability="fixed" description="verified L2-induced norm bound of the designed closed loop: method = fsfh the FSFH (lifted) bound, method = exact the exact sampled-data norm bound (NaN for canceller = ideal)"/>
    <Int32 name="canceller_order" valueReference="121" causality="calculatedParameter" variability="fixed" description="number of states of the canceller that the FMU runs (adaptive: the states of Q and of the FIR internal model; the estimator state comes on top)"/>
    <Int32 name="chat_first_lag" valueReference="122" causality="calculatedParameter" variability="fixed" description="canceller = adaptive: the lag of chat_*_1 (the first non-zero lag of the nominal sampled loop-back); 0 for the other cancellers"/>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="10" dependencies="22" dependenciesKind="fixed"/>
    <Output valueReference="11" dependencies="23" dependenciesKind="fixed"/>
    <Output valueReference="12" dependencies="1 20 24 25 140 141 142 143" dependenciesKind="fixed fixed tunable tunable tunable tunable tunable tunable"/>
    <Output valueReference="13" dependencies="2 21 24 25 140 141 142 143" dependenciesKind="fixed fixed tunable tunable tunable tunable tunable tunable"/>
    <Output valueReference="14" dependencies="1 22" dependenciesKind="constant fixed"/>
    <Output valueReference="15" dependencies="2 23" dependenciesKind="constant fixed"/>
    <Output valueReference="16" dependencies="1 2 20 21 24 25 140 141 142 143 200" dependenciesKind="discrete discrete discrete discrete discrete discrete discrete discrete discrete discrete dependent"/>
    <Output valueReference="17" dependencies="1 2 20 21 24 25 140 141 142 143 200" dependenciesKind="discrete discrete discrete discrete discrete discrete discrete discrete discrete discrete dependent"/>
    <Output valueReference="201" dependencies="1 20 24 25 140 141 142 143 200" dependenciesKind="discrete discrete discrete discrete discrete discrete discrete discrete dependent"/>
    <Output valueReference="202" dependencies="2 21 24 25 140 141 142 143 200" dependenciesKind="discrete discrete discrete discrete discrete discrete discrete discrete dependent"/>
    <Output valueReference="40" dependencies="" dependenciesKind=""/>
    <Output valueReference="41" dependencies="" dependenciesKind=""/>
    <Output valueReference="42" dependencies="" dependenciesKind=""/>
    <Output valueReference="43" dependencies="" dependenciesKind=""/>
    <Output valueReference="44" dependencies="" dependenciesKind=""/>
    <Output valueReference="45" dependencies="" dependenciesKind=""/>
    <Output valueReference="46" dependencies="" dependenciesKind=""/>
    <Output valueReference="47" dependencies="" dependenciesKind=""/>
    <Output valueReference="48" dependencies="" dependenciesKind=""/>
    <Output valueReference="49" dependencies="" dependenciesKind=""/>
    <ContinuousStateDerivative valueReference="30" dependencies="1 20 24 25 140 141 142 143" dependenciesKind="fixed fixed tunable tunable tunable tunable tunable tunable"/>
    <ContinuousStateDerivative valueReference="31" dependencies="2 21 24 25 140 141 142 143" dependenciesKind="fixed fixed tunable tunable tunable tunable tunable tunable"/>
    <ContinuousStateDerivative valueReference="32" dependencies="22" dependenciesKind="fixed"/>
    <ContinuousStateDerivative valueReference="33" dependencies="23" dependenciesKind="fixed"/>
    <ContinuousStateDerivative valueReference="34" dependencies="24" dependenciesKind="fixed"/>
    <ContinuousStateDerivative valueReference="35" dependencies="25" dependenciesKind="fixed"/>
    <ContinuousStateDerivative valueReference="150" dependencies="140" dependenciesKind="fixed"/>
    <ContinuousStateDerivative valueReference="151" dependencies="141" dependenciesKind="fixed"/>
    <ContinuousStateDerivative valueReference="152" dependencies="142" dependenciesKind="fixed"/>
    <ContinuousStateDerivative valueReference="153" dependencies="143" dependenciesKind="fixed"/>
    <InitialUnknown valueReference="10"/>
    <InitialUnknown valueReference="11"/>
    <InitialUnknown valueReference="12"/>
    <InitialUnknown valueReference="13"/>
    <InitialUnknown valueReference="14"/>
    <InitialUnknown valueReference="15"/>
    <InitialUnknown valueReference="30"/>
    <InitialUnknown valueReference="31"/>
    <InitialUnknown valueReference="32"/>
    <InitialUnknown valueReference="33"/>
    <InitialUnknown valueReference="34"/>
    <InitialUnknown valueReference="35"/>
    <InitialUnknown valueReference="150"/>
    <InitialUnknown valueReference="151"/>
    <InitialUnknown valueReference="152"/>
    <InitialUnknown valueReference="153"/>
    <InitialUnknown valueReference="120"/>
    <InitialUnknown valueReference="121"/>
    <InitialUnknown valueReference="40"/>
    <InitialUnknown valueReference="41"/>
    <InitialUnknown valueReference="42"/>
    <InitialUnknown valueReference="43"/>
    <InitialUnknown valueReference="44"/>
    <InitialUnknown valueReference="45"/>
    <InitialUnknown valueReference="46"/>
    <InitialUnknown valueReference="47"/>
    <InitialUnknown valueReference="48"/>
    <InitialUnknown valueReference="49"/>
    <InitialUnknown valueReference="122"/>
  </ModelStructure>
</fmiModelDescription>
