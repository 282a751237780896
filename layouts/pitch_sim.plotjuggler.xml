<?xml version="1.0" encoding="UTF-8"?>
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="pitch_sim" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.25;0.25;0.25;0.25" count="4">
     <DockArea name="θ and θ_ref [rad]">
      <plot mode="TimeSeries" style="Lines">
       <range left="0" right="1" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/pitch/state/pitch/position" color="#1f77b4"/>
       <curve name="/pitch/truth/pitch/position" color="#d62728"/>
       <curve name="/pitch/reference/data" color="#2ca02c"/>
      </plot>
     </DockArea>
     <DockArea name="q [rad/s]">
      <plot mode="TimeSeries" style="Lines">
       <range left="0" right="1" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/pitch/state/pitch/velocity" color="#1f77b4"/>
       <curve name="/pitch/truth/pitch/velocity" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="moment [N·m]">
      <plot mode="TimeSeries" style="Lines">
       <range left="0" right="1" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/pitch/moment/data" color="#1f77b4"/>
       <curve name="/pitch/state/pitch/effort" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="phase portrait θ–q">
      <plot mode="XYPlot" style="Lines">
       <range left="-1" right="1" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/pitch/state/pitch/velocity[/pitch/state/pitch/position]" curve_x="/pitch/state/pitch/position" curve_y="/pitch/state/pitch/velocity" color="#9467bd"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="DataLoad MCAP"/>
  <plugin ID="ROS2 Topic Subscriber"/>
 </Plugins>
</root>
